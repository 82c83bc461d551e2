"""The report's rows on windows, regions and control outcomes, from ensembles of initial states.

Each claim becomes a probability over the members of the grid points it is
about, with its Wilson 95 % interval and a verdict by the rules of
:mod:`helijax._report.verdicts` (three-way against theta = 1/2). A member's outcome
is its ``settled_regime`` where the file has one (the regime after the
settle time: where the orbit ends up, not its transient), else its
``regime``. Members that diverged numerically, or were not computed, are
left out of M; undetermined ones count in M as not doing the claimed thing.
Every setting printed is read from the file's stored config.

An ensemble sampled sequentially (``SweepSpec(adaptive=hj.Sequential(...))``, issue 27) ran a
data-dependent number of members per cell, so the fixed-size Wilson interval on all of them is
no longer a 95 % statement. Its rows therefore use, per claim, a rule that is exact for the
design (:func:`sequential_of`): the claim the stopping rule was calibrated for (its outcome and
threshold, at one cell) takes the stored ``sequential_verdict`` (its false-verdict rate is at
most the rule's alpha at every p, :mod:`helijax._analysis.sequential`); every other claim, and
every pooled one, uses only the first round's members, which every cell ran whatever its
outcomes (a fixed sample: the ordinary Wilson rule holds for it). The rows say which. A file
sampled on pooled claims (``Sequential(pools=...)``): a window or region row whose claim is one
of the pools takes the rule's verdict, replayed on the file's members (:func:`pooled_sequential_text`);
its per-point verdicts and shares, and every claim that is no pool, use the first round.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from . import verdicts as V
from .._analysis.regimes import Regime as R
from .._analysis.regimes import member_outcomes

#: The regimes the paper names in Fig. 6c (its colours): the rest (unbounded, ...) it does not.
PAPER_REGIMES = (R.SINK, R.PERIODIC, R.QUASI_PERIODIC, R.CHAOTIC)


def outcomes(ds) -> tuple[np.ndarray, np.ndarray]:
    """Per (*grid, member): the Regime code of each member's outcome, and whether it counts
    (:func:`helijax._analysis.regimes.member_outcomes`)."""
    var = "settled_regime" if "settled_regime" in ds else "regime"
    if "member" not in ds[var].dims:
        raise ValueError(f"{var} has no member dimension: not an ensemble sweep")
    return member_outcomes(ds[var].transpose(..., "member").values)


def ensemble_text(ds) -> str:
    """The ensemble of a file, from its config: e.g. "32 members within 0.001 of the origin, seed 0"."""
    c = json.loads(ds.attrs["config_json"])
    e = c.get("ensemble")
    if not e:
        return "one orbit per point"
    seq = sequential_of(ds)
    run = f"{int(np.sum(ds['members_used'].values)) if 'members_used' in ds else '?'} members run"
    if seq is None:
        more = ""
    elif seq.outcomes:
        more = (f", sampled sequentially ({seq.first} members, then {seq.step} more per round while "
                f"P({'/'.join(seq.outcomes)}) > {seq.threshold:g} is undecided; {run})")
    elif seq.pools:
        more = (f", sampled sequentially ({seq.first} members, then {seq.step} more per round at the cells of a "
                f"pooled claim still undecided; {run})")
    else:
        more = (f", the first {seq.first} members at every cell but the ones named before the run (full_at), "
                f"which ran all; {run}")
    if e.get("lo") is not None:
        return f"{e['n']} members in the box {e['lo']}..{e['hi']} ({e['sampler']}), seed {e['seed']}{more}"
    centre = e.get("around") or c.get("y0")
    at = "the origin" if centre is not None and not any(centre) else f"{list(centre)}"
    return f"{e['n']} members within {e['scale']:g} of {at}, seed {e['seed']}{more}"


def sequential_of(ds):
    """The :class:`~helijax.Sequential` a file's ensemble was sampled with, or None (a fixed ensemble)."""
    from .._sweep.refinement import refinement_from

    a = json.loads(ds.attrs.get("config_json", "{}")).get("adaptive")
    return refinement_from(a) if isinstance(a, dict) and a.get("kind") == "sequential" else None


def first_round(codes: np.ndarray, valid: np.ndarray, seq) -> tuple[np.ndarray, np.ndarray]:
    """``codes`` and ``valid`` (..., member) cut to the first round's members of a sequential ensemble
    (every cell ran them, whatever its outcomes: a fixed sample); unchanged for a fixed ensemble."""
    if seq is None:
        return codes, valid
    return codes[..., :seq.first], valid[..., :seq.first]


def is_fixed_cell(seq, coords: Sequence[np.ndarray], point: Sequence[float]) -> bool:
    """Whether the cell nearest ``point`` ran every member as a fixed ensemble (``Sequential(full_at=...)``)."""
    if seq is None or not seq.full_at:
        return False
    shape = tuple(len(c) for c in coords)
    flat = np.ravel_multi_index([int(np.argmin(np.abs(np.asarray(c, float) - x))) for c, x in zip(coords, point)],
                                shape)
    return bool(np.isin(flat, seq.fixed_cells(coords)))


def first_round_note(seq) -> str:
    """The reason's note for a row computed from the first round of a sequential ensemble ('' otherwise)."""
    if seq is None:
        return ""
    return (f"; the ensemble was sampled sequentially (stopping rule on P({'/'.join(seq.outcomes)}) > "
            f"{seq.threshold:g}): this claim uses the first round's {seq.first} members per cell, a fixed sample")


def pool_record(ds, seq, claimed: Sequence[int], intervals: Sequence[tuple[float, float]], outside: bool = False
                ) -> dict | None:
    """The stored record of the sequential pool whose claim is this one (its regimes, its intervals of the
    first axis, inside or outside), or None where the design had no such pool."""
    if seq is None or not seq.pools:
        return None
    want = ({int(c) for c in claimed}, tuple((float(a), float(b)) for a, b in intervals), bool(outside))
    recs = json.loads(ds.attrs.get("sequential_pools_json", "[]"))
    for i, (outs, iv, out) in enumerate(seq.pools):
        if ({int(R[o.upper()]) for o in outs} == want[0] and out == want[2] and len(iv) == len(want[1])
                and np.allclose(np.asarray(iv, float), np.asarray(want[1], float), rtol=0, atol=1e-12)):
            return recs[i] if i < len(recs) else None
    return None


def fixed_mask(seq, coords: Sequence[np.ndarray]) -> np.ndarray:
    """Per cell of the grid ``coords``: whether it ran every member as a fixed ensemble (``full_at``)."""
    fixed = np.zeros(tuple(len(c) for c in coords), bool)
    if seq is not None:
        fixed.flat[seq.fixed_cells(coords)] = True
    return fixed


def design_valid(valid: np.ndarray, seq, coords: Sequence[np.ndarray]) -> np.ndarray:
    """``valid`` (*grid, member) of a sequential file with every member after the first round left out
    except at its ``full_at`` cells (which ran a fixed ensemble): the members a fixed design gives."""
    if seq is None:
        return valid
    out = np.array(valid, bool)
    out[..., seq.first:] &= fixed_mask(seq, coords)[..., None]
    return out


def pooled_sequential_text(seq, rule, hit, valid, rec) -> tuple[str, str, str]:
    """A pooled claim of a sequential pool: (verdict, the p [low, high] text, the reason), the rule replayed on
    the pool's members in order (:func:`helijax._sweep.rounds.pool_decision`; it stops where the run did)."""
    from .._analysis.sequential import AGREES as S_AGREES, DIFFERS as S_DIFFERS
    from .._analysis.stats import wilson
    from .._sweep.rounds import pool_decision, pooled_share

    code, look = pool_decision(rule, hit, valid)
    n_m = rule.ns[look]
    count, m, runs, hits = pooled_share(hit[:, :n_m], valid[:, :n_m])
    lo, hi = (float(x) for x in wilson(count, max(m, 1.0), rule.zs[look]))
    verdict = V.AGREES if code == S_AGREES else V.DIFFERS if code == S_DIFFERS else V.MIXED if m else V.UNRESOLVED
    if rec is not None and int(rec.get("verdict", code)) != code:  # the file and the replay disagree: say so
        return (V.UNRESOLVED, f"p {hits / max(runs, 1):.2f}, M = {runs}",
                f"the stored sequential verdict ({rec.get('verdict')}) differs from the rule replayed on the file "
                f"({code}): the file is not the run it says it is")
    text = (f"p {hits / max(runs, 1):.2f} [{lo:.2f}, {hi:.2f}], M = {runs} runs of {int(m)} members "
            f"(sequential: {n_m} of a budget of {rule.ns[-1]} per point)")
    reason = (f"claim p > {seq.threshold:g}; the sequential rule's verdict on the pooled share, stopped at look "
              f"{look + 1} of {len(rule.ns)} ({rule.describe()}); interval at z = {rule.zs[look]:.2f} with each "
              f"member's runs one draw (effective size = members)")
    return verdict, text, reason


def is_sequential_claim(seq, claimed: Sequence[int], threshold: float = V.TYPICAL, side: str = "above") -> bool:
    """Whether a cell claim ``P(claimed) > threshold`` is the one the stopping rule was calibrated for."""
    return (seq is not None and side == "above" and abs(seq.threshold - threshold) < 1e-12
            and {int(R[o.upper()]) for o in seq.outcomes} == {int(c) for c in claimed})


def sequential_cell_row(Row: Callable[..., Any], claim: str, paper: str, ds, coords, point, codes, valid,
                        claimed: Sequence[int], settings: str, seq):
    """A cell claim that is the sequential rule's own: its stored verdict, with the interval at the z of the
    look where the cell stopped (the rule's, wider than 1.96: the price of looking more than once)."""
    from .._analysis.sequential import AGREES as S_AGREES, DIFFERS as S_DIFFERS
    from .._analysis.stats import wilson

    i = int(np.argmin(np.abs(np.asarray(coords[0]) - point[0])))
    j = int(np.argmin(np.abs(np.asarray(coords[1]) - point[1])))
    hit, ok = np.isin(codes[i, j], list(claimed)), valid[i, j]
    count, n = int(np.sum(hit & ok)), int(ok.sum())
    rule = seq.rule(int(codes.shape[-1]))
    used = int(np.asarray(ds["members_used"].values)[i, j])
    look = int(np.searchsorted(rule.ns, used))
    code = int(np.asarray(ds["sequential_verdict"].values)[i, j])
    verdict = V.AGREES if code == S_AGREES else V.DIFFERS if code == S_DIFFERS else V.MIXED if n else V.UNRESOLVED
    lo, hi = (float(x) for x in wilson(count, max(n, 1), rule.zs[min(look, len(rule.zs) - 1)]))
    text = (f"p {count / max(n, 1):.2f} [{lo:.2f}, {hi:.2f}], M = {n} of a budget of {rule.ns[-1]} (sequential) at the "
            f"nearest cell ({coords[0][i]:.3f}, {coords[1][j]:.3f}); {_shares(codes[i, j], ok)}")
    reason = (f"claim p > {seq.threshold:g}; the sequential rule's verdict, stopped at look {look + 1} of "
              f"{len(rule.ns)} ({rule.describe()}); interval at z = {rule.zs[min(look, len(rule.zs) - 1)]:.2f}")
    return Row(claim, paper, text, settings, verdict, reason)


def _names(codes: Iterable[int]) -> str:
    return "/".join(R(int(c)).name.lower() for c in codes)


def _shares(codes: np.ndarray, valid: np.ndarray, top: int = 3) -> str:
    """The most frequent outcomes over every counted member, each with its interval."""
    n = int(valid.sum())
    if n == 0:
        return "no member counted"
    found = np.unique(codes[valid])
    counts = sorted(((int(np.sum(valid & (codes == c))), int(c)) for c in found), reverse=True)[:top]
    parts = []
    for cnt, c in counts:
        v = V.share_verdict(cnt, n)
        parts.append(f"{R(c).name.lower()} {v.p:.2f} [{v.low:.2f}, {v.high:.2f}]")
    return ", ".join(parts)


def window_row(Row: Callable[..., Any], claim: str, printed: tuple[float, float], x, codes, valid,
               claimed: Sequence[int], settings: str, axis: str, seq=None, pool: dict | None = None):
    """A claimed window of a 1-D ensemble sweep: inside it, the claimed regimes are the majority outcome.

    The members of every grid point inside ``printed`` are pooled; the helijax
    column gives p [low, high], M, the per-point verdicts, and the span of the
    points where the claimed regimes are the majority on their own. From a
    sequential file (``seq``): the pooled verdict is the stopping rule's where the
    design had this claim as a pool (``pool``, :func:`pool_record`), else the first
    round's; the per-point verdicts and shares are the first round's (a fixed sample).
    """
    x = np.asarray(x, float)
    lo, hi = printed
    m = V.inside(x, [printed])
    if not m.any():
        return Row(claim, f"[{lo}, {hi}]", "no grid point inside", settings, V.UNRESOLVED,
                   "the ensemble grid has no point in this interval")
    c1, v1 = first_round(codes, valid, seq)
    hit, hit1 = np.isin(codes, list(claimed)), np.isin(c1, list(claimed))
    pv = V.pooled_verdict(hit1[m], v1[m])
    ext = V.dominant_extent(x, [v.verdict for v in V.point_verdicts(hit1, v1)])
    where = (f"{_names(claimed)} the majority at {axis} in [{ext[0]:.4f}, {ext[1]:.4f}] of the grid"
             if ext else f"{_names(claimed)} the majority at no grid point")
    paper = f"[{lo}, {hi}]: {_names(claimed)}"
    shares = f"inside, the members end {_shares(c1[m], v1[m])}"
    if seq is not None and pool is not None:
        verdict, text, reason = pooled_sequential_text(seq, seq.rule(int(codes.shape[-1])), hit[m], valid[m], pool)
        return Row(claim, paper, f"{text} over {pv.points} points{_tally(pv)}; {where}", settings, verdict,
                   f"{reason}; per point and {shares}: the first round's {seq.first} members")
    return Row(claim, paper, f"{pv.text()}; {where}", settings, pv.pooled.verdict,
               f"{pv.pooled.rule()}; {shares}{first_round_note(seq)}")


def _tally(pv) -> str:
    t = ", ".join(f"{k} {pv.per_point[k]}" for k in (V.AGREES, V.MIXED, V.DIFFERS, V.UNRESOLVED) if pv.per_point.get(k))
    return f" (first round per point: {t})" if t else ""


def outside_row(Row: Callable[..., Any], claim: str, x, codes, valid, excluded: Sequence[tuple[float, float]],
                settings: str, claimed: Sequence[int] = (R.SINK,), seq=None, pool: dict | None = None):
    """The paper's "outside those windows, L1 < 0: a sink": sinks the majority over the points outside
    (a sequential file: as :func:`window_row`)."""
    out = ~V.inside(x, excluded)
    if not out.any():
        return Row(claim, "L1 < 0: sink (stable)", "no grid point outside the windows", settings, V.UNRESOLVED,
                   "the ensemble grid lies inside the windows")
    c1, v1 = first_round(codes, valid, seq)
    hit, hit1 = np.isin(codes, list(claimed)), np.isin(c1, list(claimed))
    pv = V.pooled_verdict(hit1[out], v1[out])
    shares = f"outside, the members end {_shares(c1[out], v1[out])}"
    if seq is not None and pool is not None:
        verdict, text, reason = pooled_sequential_text(seq, seq.rule(int(codes.shape[-1])), hit[out], valid[out],
                                                       pool)
        return Row(claim, "L1 < 0: sink (stable)", f"{text} over {pv.points} points{_tally(pv)}", settings, verdict,
                   f"{reason}; per point and {shares}: the first round's {seq.first} members")
    return Row(claim, "L1 < 0: sink (stable)", pv.text(), settings, pv.pooled.verdict,
               f"{pv.pooled.rule()}; {shares}{first_round_note(seq)}")


def region_row(Row: Callable[..., Any], claim: str, paper: str, codes, valid, claimed: Sequence[int],
               settings: str):
    """A claim about a whole map: every cell's members pooled."""
    hit = np.isin(codes, list(claimed)).reshape(-1, codes.shape[-1])
    pv = V.pooled_verdict(hit, valid.reshape(hit.shape))
    return Row(claim, paper, f"{pv.text()}; the members end {_shares(codes, valid, top=4)}", settings,
               pv.pooled.verdict, f"{pv.pooled.rule()} (p: the share ending {_names(claimed)})")


def cell_row(Row: Callable[..., Any], claim: str, paper: str, coords: tuple[np.ndarray, np.ndarray],
             point: tuple[float, float], codes, valid, claimed: Sequence[int], settings: str):
    """A claimed regime at a point of a 2-D map: its nearest cell's members."""
    i = int(np.argmin(np.abs(np.asarray(coords[0]) - point[0])))
    j = int(np.argmin(np.abs(np.asarray(coords[1]) - point[1])))
    hit, ok = np.isin(codes[i, j], list(claimed)), valid[i, j]
    v = V.share_verdict(int(np.sum(hit & ok)), int(ok.sum()))
    return Row(claim, paper, f"{v.text()} at the nearest cell ({coords[0][i]:.3f}, {coords[1][j]:.3f}); "
               f"{_shares(codes[i, j], ok)}", settings, v.verdict, v.rule())


def equilibrium_hits(ds) -> tuple[np.ndarray, dict[str, int]]:
    """The stored known-equilibrium index per (*grid, member) and name -> index (from the flags)."""
    da = ds["equilibrium"].transpose(..., "member")
    v = np.asarray(da.values)
    idx = np.where(np.isfinite(v), v, -1).astype(np.int64) if v.dtype.kind == "f" else v.astype(np.int64)
    meanings = str(da.attrs.get("flag_meanings", "")).split()
    values = np.atleast_1d(np.asarray(da.attrs.get("flag_values", list(range(-1, len(meanings) - 1))))).tolist()
    return idx, {m: int(c) for c, m in zip(values, meanings) if int(c) >= 0}


def control_row(Row: Callable[..., Any], claim: str, paper: str, hit_k, valid_k, settings: str):
    """A claimed outcome of the control at one gain, over switch-on times (rows) and members (columns)."""
    pv = V.pooled_verdict(hit_k, valid_k)
    return Row(claim, paper, pv.text().replace(" points", " switch-on times").replace(" point ", " switch-on time "),
               settings, pv.pooled.verdict, pv.pooled.rule())


def outcome_table(ds, codes, valid) -> list[str]:
    """Per gain k: the share of every outcome (a known equilibrium reached, else the regime), with intervals
    (members as clusters, see :func:`helijax._analysis.stats.effective_size`)."""
    idx, names = equilibrium_hits(ds) if "equilibrium" in ds else (np.full(codes.shape, -1), {})
    inv = {c: n for n, c in names.items()}
    label = np.where(idx >= 0, idx + 100, codes)  # equilibria and regimes in one code space
    lines = []
    for ki, k in enumerate(np.asarray(ds["k"].values)):
        lab, ok = label[ki], valid[ki]
        n = int(ok.sum())
        parts = []
        for c in np.unique(lab[ok]):
            v = V.pooled_verdict(lab == c, ok).pooled  # a member's switch-on times are one cluster
            name = inv[int(c) - 100] if c >= 100 else R(int(c)).name.lower()
            parts.append(f"{name} {v.p:.2f} [{v.low:.2f}, {v.high:.2f}]")
        lines.append(f"k = {k:g} (M = {n}): " + (", ".join(parts) if parts else "no member counted"))
    return lines


def attractor_text(ds) -> str:
    """How many attractors the members of the points found (``n_attractors``), e.g. "1 at 20 points, 2 at 11"."""
    if "n_attractors" not in ds:
        return ""
    n = np.asarray(ds["n_attractors"].values).ravel()
    n = n[n >= 0]
    if n.size == 0:
        return ""
    vals, cnt = np.unique(n, return_counts=True)
    return ("attractors found among a point's members (bounded ones, escapes not counted): "
            + ", ".join(f"{v} at {c} point{'s' if c != 1 else ''}" for v, c in zip(vals, cnt)))
