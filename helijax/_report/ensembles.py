"""Report rows for the ensemble claims: windows, regions, Fig. 6d points and control outcomes as probabilities.
"""

from __future__ import annotations


import json
import math

import numpy as np
from jaxtyping import ArrayLike, Float, Int

from .. import _paper as paper
from .._equilibria import exact_exponents, find_equilibria
from .._model import HeliParams, vector_field
from .._store import load
from . import fractions as FR
from . import verdicts as V
from .claims import lyapunov_value_row
from .tables import R, Row, _pm, file_config, sweep_settings

# --- the ensemble rows (issue 10): windows, regions and control outcomes as probabilities ----------


def window_fraction_rows(fr, claim_sets, label: str) -> dict[str, Row]:
    """Rows of a 1-D ensemble sweep: each claimed window its grid covers (by claim), and "outside" them.

    A sequential file (issue 27) whose design pooled a row's claim (``Sequential(pools=...)``) gives that
    row the stopping rule's verdict; any other claim of it uses the first round (:mod:`.fractions`)."""
    fx, (codes, valid), fsets = fr[label].values, FR.outcomes(fr), sweep_settings(fr)
    seq = FR.sequential_of(fr)
    out = {}
    for printed, names, claim in claim_sets:
        if V.inside(fx, [printed]).any():
            claimed = [R[n.upper()] for n in sorted(names)]
            out[claim] = FR.window_row(Row, claim, printed, fx, codes, valid, claimed, fsets, label, seq=seq,
                                       pool=FR.pool_record(fr, seq, claimed, [printed]))
    excluded = [c[0] for c in claim_sets]
    out["outside"] = FR.outside_row(Row, f"{label} outside those intervals, near them (Sect. 4; ensembles)", fx,
                                    codes, valid, excluded, fsets, seq=seq,
                                    pool=FR.pool_record(fr, seq, [R.SINK], excluded, outside=True))
    return out


def window_pools(stem: str) -> list[dict]:
    """The pools (``Sequential(pools=...)``) of the rows :func:`window_fraction_rows` gives for ``stem``: each
    claimed window and "outside" them one pool, so that the stopping rule decides exactly the rows' claims
    (the sequential design of ``ADAPTIVE`` in :mod:`.jobs`)."""
    claim_sets, _ = WINDOW_CLAIMS[stem]
    pools = [{"outcome": sorted(names), "within": [list(printed)], "outside": False}
             for printed, names, _ in claim_sets]
    return pools + [{"outcome": ["sink"], "within": [list(c[0]) for c in claim_sets], "outside": True}]


def map_fraction_rows(fm) -> list[Row]:
    """Rows of the ensemble map: the paper's regimes over the whole map, and its four marked points."""
    codes, valid = FR.outcomes(fm)
    fsets = sweep_settings(fm)
    # A sequential ensemble (issue 27): a full_at cell's claims on all its members (a fixed design), the
    # rule's own claim elsewhere by its verdict, every other and every pooled claim on the first round.
    seq = FR.sequential_of(fm)
    (c1, v1), note = FR.first_round(codes, valid, seq), FR.first_round_note(seq)
    rows = [FR.region_row(Row, "Fig. 6c map (ensembles): orbits end in the paper's regimes",
                          "chaotic, periodic/quasi-periodic or stable everywhere", c1, v1, FR.PAPER_REGIMES,
                          fsets)]
    rows[0].reason += note
    coords = (fm.I_y.values, fm.I_z.values)
    for name, ((iy, iz), claim, _, _) in paper.FIG6D.items():
        label, claimed = f"Fig. 6c map at ({iy}, {iz}) (ensembles)", [R[claim.upper()]]
        if FR.is_fixed_cell(seq, coords, (iy, iz)):
            rows.append(FR.cell_row(Row, label, claim, coords, (iy, iz), codes, valid, claimed, fsets))
            rows[-1].reason += ("; the ensemble was sampled sequentially, but this cell ran every member as a "
                                "fixed ensemble (chosen before any ran: Sequential full_at)")
        elif FR.is_sequential_claim(seq, claimed):
            rows.append(FR.sequential_cell_row(Row, label, claim, fm, coords, (iy, iz), codes, valid, claimed,
                                               fsets, seq))
        else:
            rows.append(FR.cell_row(Row, label, claim, coords, (iy, iz), c1, v1, claimed, fsets))
            rows[-1].reason += note
    return rows


def point_fraction_rows(fp) -> list[Row]:
    """Rows of the Fig. 6d ensemble: per marked point, P(claimed regime), and each printed exponent against
    the members that end in that regime: against the exact value where theory gives one (a sink's
    eigenvalues, the zero exponent along the flow), else per attractor (:func:`attractor_value_row`)."""
    codes, valid = FR.outcomes(fp)
    fsets = sweep_settings(fp)
    var = "lyapunov_settled" if "lyapunov_settled" in fp else "lyapunov"
    lam_all = np.asarray(fp[var].transpose("I_y", "I_z", "member", ...).values)
    rows = []
    for name, ((iy, iz), claim, l1p, l2p) in paper.FIG6D.items():
        label = f"Fig. 6d point ({iy}, {iz})"
        rows.append(FR.cell_row(Row, f"{label} regime (ensemble)", claim, (fp.I_y.values, fp.I_z.values),
                                (iy, iz), codes, valid, [R[claim.upper()]], fsets))
        i = int(np.argmin(np.abs(fp.I_y.values - iy)))
        j = int(np.argmin(np.abs(fp.I_z.values - iz)))
        sel = valid[i, j] & (codes[i, j] == R[claim.upper()])
        lam = lam_all[i, j][sel]
        fin = lam[np.all(np.isfinite(lam[:, :2]), axis=1)] if lam.size else lam  # for the exact values
        exact = None
        if claim == "sink" and sel.any():  # a sink's exponents are the real parts of its eigenvalues
            y_end = np.asarray(fp.final_state.transpose("I_y", "I_z", "member", ...).values)[i, j][sel][0]
            exact = exact_exponents(vector_field, y_end, HeliParams(**{**file_config(fp)["params"], "I_y": iy,
                                                                      "I_z": iz}), tol=1e-6)
        aid = (np.asarray(fp["attractor"].transpose("I_y", "I_z", "member").values)[i, j][sel]
               if "attractor" in fp else np.zeros(int(sel.sum()), int))
        for k, pv in ((0, l1p), (1, l2p)):
            c = f"{label} L{k + 1} (ensemble members ending {claim})"
            if k in FLOW_EXPONENTS.get(claim, ()):
                known = {"exact": 0.0, "why": f"the exponent along the flow of a {claim} orbit is exactly 0"}
            else:
                known = None if exact is None else {"exact": float(exact[k])}
            if known is not None and len(fin) >= 2:
                s = float(np.std(fin[:, k], ddof=1))
                rows.append(lyapunov_value_row(c, pv, float(np.mean(fin[:, k])), s / math.sqrt(len(fin)), fsets,
                                               scatter=s, **known))
                continue
            rows.append(attractor_value_row(c, pv, lam[:, k], aid, claim, fsets))
    return rows


#: Which exponents (0-based, in decreasing order) are exactly 0 on a bounded non-equilibrium attractor of
#: each regime: the one along the flow, and a torus's second one. A printed 0 there is exact, not a run.
FLOW_EXPONENTS = {"periodic": (0,), "quasi_periodic": (0, 1), "chaotic": (1,)}
#: Members an attractor needs before its exponents are compared: two give a scatter, a third a usable one.
MIN_ATTRACTOR_MEMBERS = 3
#: Share of one-run values a "typical run" lies among, and the confidence of the tolerance bounds.
RUN_CONTENT, RUN_CONFIDENCE = 0.95, 0.95


def tolerance_factors(n: int, content: float = RUN_CONTENT, confidence: float = RUN_CONFIDENCE
                      ) -> tuple[float, float]:
    """Two-sided normal tolerance factors (Howe 1969) from n runs: mean ± k_out s holds at least
    ``content`` of all runs with ``confidence``; mean ± k_in s holds at most ``content`` of them with
    ``confidence``. A value beyond k_out s is outside the middle ``content`` of runs (with that
    confidence); one within k_in s is inside it; between, the n runs cannot say."""
    from scipy import stats

    z = float(stats.norm.ppf(0.5 + content / 2))
    base = (n - 1) * (1.0 + 1.0 / n)
    k_out = z * math.sqrt(base / float(stats.chi2.ppf(1.0 - confidence, n - 1)))
    k_in = z * math.sqrt(base / float(stats.chi2.ppf(confidence, n - 1)))
    return k_out, k_in


def attractor_value_row(claim: str, printed: float, lam: Float[ArrayLike, " m"], attractor: Int[ArrayLike, " m"],
                        regime: str, settings: str) -> Row:
    """A printed finite-run exponent against the attractors the ensemble's members end on.

    The printed value is one finite run on one attractor, so it is compared
    with each attractor of the claimed regime separately, never with a pool
    of members from several: the pool's mean moves with the attractors'
    shares, which the arithmetic picks (issue 10: native and XLA pooled the
    chaotic members of (0.239, 0.238) to 0.40 and 0.31, one each side of a
    2-s.e. bound). Per attractor with n >= MIN_ATTRACTOR_MEMBERS members, the
    question is whether the printed value is a typical run, one of the middle
    95 % of runs, answered three ways like the shares' verdicts: **agrees**
    when it lies within the inner tolerance bound (:func:`tolerance_factors`)
    of some attractor, **differs** when it lies beyond the outer bound of
    every one, **mixed** otherwise (the n runs cannot tell whether it is in
    the middle 95 %). A definite verdict is then a 95 % statement about the
    attractor's run-to-run distribution, so another draw of members moves it
    to the other definite verdict only rarely.
    """
    lam, attractor = np.asarray(lam, float), np.asarray(attractor)
    ok = np.isfinite(lam)
    groups = []
    for a in np.unique(attractor[ok]):
        x = lam[ok & (attractor == a)]
        if len(x) >= MIN_ATTRACTOR_MEMBERS:
            m, s = float(np.mean(x)), float(np.std(x, ddof=1))
            k_out, k_in = tolerance_factors(len(x))
            z = abs(printed - m) / max(s, 1e-300)
            groups.append((int(a), len(x), m, s, z, k_out, k_in))
    if not groups:
        return Row(claim, f"{printed:g}", f"{int(ok.sum())} members end {regime}, on no attractor with "
                   f"{MIN_ATTRACTOR_MEMBERS} or more of them", settings, "unresolved",
                   "too few members on one attractor to know its run-to-run scatter")
    groups.sort(key=lambda g: -g[1])
    text = "; ".join(f"attractor {a}: {_pm(m, s / math.sqrt(n))} ({n} members, one run ± {s:.3f})"
                     for a, n, m, s, *_ in groups)
    a, n, m, s, z, k_out, k_in = min(groups, key=lambda g: g[4] / g[5])
    if any(g[4] <= g[6] for g in groups):
        return Row(claim, f"{printed:g}", text, settings, "agrees", "")
    where = f"nearest: attractor {a}, {z:.1f} run s.d. from its mean"
    if all(g[4] > g[5] for g in groups):
        return Row(claim, f"{printed:g}", text, settings, "differs",
                   f"outside the middle 95 % of one-run values of every attractor ({where}, bound {k_out:.1f})")
    return Row(claim, f"{printed:g}", text, settings, "mixed",
               f"between the tolerance bounds of the middle 95 % of one-run values ({where}, bounds "
               f"{k_in:.1f}..{k_out:.1f}): {n} runs cannot tell")


def control_fraction_rows(cp, E3) -> tuple[list[Row], list[str]]:
    """Rows of the control's ensemble sweep (k x t_on x member): P(claimed outcome) at the paper's gains,
    and the share of every outcome at every gain (for the section's text)."""
    codes, valid = FR.outcomes(cp)
    # A sequential file (issue 27): the members a fixed design gives, every member at the full_at cells (the
    # paper's gains in --full and --quick: the same members as the fixed run), the first round elsewhere.
    seq = FR.sequential_of(cp)
    valid = FR.design_valid(valid, seq, (cp.k.values, cp.t_on.values))
    idx, names = FR.equilibrium_hits(cp)
    cstates = json.loads(cp.attrs.get("equilibrium_states_json", "{}"))
    ks = [float(k) for k in cp.k.values]
    csets = f"over t_on in [{cp.t_on.values.min():g}, {cp.t_on.values.max():g}] s: {sweep_settings(cp)}"
    rows = []
    for kval, claim in ((7.0, paper.CONTROL_K7), (18.0, paper.CONTROL_K18)):
        if kval not in ks:
            continue
        ki = ks.index(kval)
        if claim == "E3":
            # The stable equilibrium the search found at this gain that is the computed E3 (not the printed one).
            own = [n for n in cstates if n.startswith(f"k{kval:g}_")]
            near = min(own, key=lambda n: np.linalg.norm(np.asarray(cstates[n]) - E3)) if own else None
            ok = near is not None and np.linalg.norm(np.asarray(cstates[near]) - E3) < 1e-3
            hit = idx[ki] == names[near] if ok else np.zeros(idx[ki].shape, bool)
        else:
            hit = codes[ki] == R[claim.upper()]
        rows.append(FR.control_row(Row, f"control k = {kval:g}: P({claim}) over switch-on times and members",
                                   f"{claim} (single run)", hit, valid[ki], csets))
        if seq is not None:
            full = bool(FR.fixed_mask(seq, (cp.k.values, cp.t_on.values))[ki].all())
            rows[-1].reason += ("; the ensemble was sampled sequentially, but this gain's cells ran every member "
                                "(chosen before any ran: Sequential full_at)" if full else FR.first_round_note(seq))
    return rows, FR.outcome_table(cp, codes, valid)


#: The claims the 1-D ensemble sweeps check, by file stem: (printed window, regimes, claim), axis name.
WINDOW_CLAIMS = {
    "fig6a_fractions": (((paper.IZ_CHAOS, {"chaotic"}, "chaotic I_z interval (Fig. 6a)"),
                         (paper.IZ_ZERO_L1, {"periodic", "quasi_periodic"}, "L1 = 0 I_z interval (Fig. 6a)")), "I_z"),
    "fig6b_fractions": (((paper.IY_CHAOS, {"chaotic"}, "chaotic I_y interval (Fig. 6b)"),
                         (paper.IY_PERIODIC, {"periodic", "quasi_periodic"}, "periodic I_y interval (Fig. 6b)")),
                        "I_y"),
}
#: The ensemble sweeps of the report (issue 10), in JOBS.
ENSEMBLE_JOBS = ("fig6a_fractions", "fig6b_fractions", "fig6c_fractions", "fig7_control_probability",
                 "fig6d_fractions")


def ensemble_rows(paths: dict[str, str]) -> list[Row]:
    """Every row the ensemble files among ``paths`` (stem -> file) give, in report order (the backend check)."""
    rows = []
    for key, (claim_sets, label) in WINDOW_CLAIMS.items():
        if key in paths:
            rows += list(window_fraction_rows(load(paths[key]), claim_sets, label).values())
    if "fig6c_fractions" in paths:
        rows += map_fraction_rows(load(paths["fig6c_fractions"]))
    if "fig6d_fractions" in paths:
        rows += point_fraction_rows(load(paths["fig6d_fractions"]))
    if "fig7_control_probability" in paths:
        E3 = find_equilibria(HeliParams(**paper.SEC34, k=18.0, beta=paper.CONTROL_BETA), t=float("inf"))
        E3 = np.asarray(E3.states[E3.nearest(np.asarray(paper.E3))])
        rows += control_fraction_rows(load(paths["fig7_control_probability"]), E3)[0]
    return rows
