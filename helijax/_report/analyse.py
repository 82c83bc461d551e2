"""The report's sections: every row computed from this run's result files, then the report rendered as Markdown.
"""

from __future__ import annotations


import concurrent.futures
import importlib.util
import json
import math
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from .. import _paper as paper
from .._equilibria import exact_exponents, find_equilibria
from .._model import HeliParams, divergence, vector_field
from .._analysis.regimes import zero_band
from .._store import load
from . import fractions as FR
from .claims import ONSET_MEMBERS, chaos_ensemble, interval_row, lyapunov_value_row, onset_ensemble, onset_ensemble_row, onset_time, regime_intervals, stable_claim_row
from .ensembles import control_fraction_rows, map_fraction_rows, point_fraction_rows, window_fraction_rows
from .equilibria import equilibrium_rows
from .bifurcation import cycle_curves, fig6c_curves
from .jobs import Context, check_backend
from .tables import R, Row, _pm, file_config, run_params, spectrum_settings, sweep_settings, trajectory_settings

#: The files whose figures the report embeds, in the order it asks for them: drawn ahead by :class:`_Figures`.
FIGURE_FILES = ("fig3_modes", "fig4_basin", "fig4b_trajectories", "fig5_onset", "fig6a_Iz", "fig6a_fractions",
                "fig6b_Iy", "fig6b_fractions", "fig6c_inertia_map", "fig6c_fractions", "fig6d_points",
                "fig7_control", "fig7_switch_on", "fig7_control_probability")


class _Figures:
    """The report's figures, drawn by a second process (``helijax.plot.batch``) while this one computes rows.

    Both are single-threaded; on 2 cores the quick report's 50 figures (about 30 s in-process) then cost
    little wall time. A file whose figures the child could not draw, or one it was not given, is drawn
    in-process, so an error surfaces here with its traceback.
    """

    def __init__(self, ctx: Context, paths: dict[str, str]):
        self.ctx, self.done, self.proc = ctx, {}, None
        ahead = [paths[k] for k in FIGURE_FILES if k in paths]
        if not ahead or importlib.util.find_spec("matplotlib") is None:
            return
        self.proc = subprocess.Popen([sys.executable, "-m", "helijax.plot.batch", str(ctx.figs), *ahead],
                                     stdout=subprocess.PIPE, text=True)
        self.ahead = set(ahead)

    def get(self, path: str) -> list[str]:
        while self.proc is not None and path in self.ahead and path not in self.done:
            line = self.proc.stdout.readline()
            if not line:  # the child died: draw the rest here
                self.close()
                break
            msg = json.loads(line)
            self.done[msg["path"]] = msg.get("figures")
        figs = self.done.get(path)
        if figs is None:
            try:
                from ..plot import plot_file
            except ImportError as exc:  # matplotlib missing: the table is still written
                print(f"helijax: no figures ({exc})", file=sys.stderr)
                return []
            figs = plot_file(path, str(self.ctx.figs))
        return [os.path.relpath(p, self.ctx.out) for p in figs]

    def close(self, kill: bool = False) -> None:
        if self.proc is not None:
            if kill:
                self.proc.kill()
            self.proc.stdout.close()
            if self.proc.wait(timeout=60) != 0 and not kill:
                print(f"helijax: the figure process exited with {self.proc.returncode}; drawing in-process",
                      file=sys.stderr)
            self.proc = None




def _onset_figure(ctx: Context, onsets: np.ndarray) -> list[str]:
    try:
        from ..plot import onset_histogram, plt
    except ImportError:  # matplotlib missing: said once by _Figures.get
        return []
    fig = onset_histogram(onsets, paper.ONSET_TIME)
    path = ctx.figs / "fig5_onset_ensemble.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [os.path.relpath(path, ctx.out)]


#: Starts along the chaotic orbit of Fig. 3f for the ensemble L1 (32 runs: the mean is then 5 s.e. from the
#: printed value, not 2.2 (8 runs), so the verdict stands on any backend).
CHAOS_MEMBERS = {"smoke": 2, "quick": 32, "full": 64}


def _onset(mode: str):
    """The onset ensemble of Sect. 3.4 (a vmapped Dopri8 solve, 20 s in --full)."""
    return onset_ensemble(HeliParams(**paper.SEC34), ONSET_MEMBERS[mode])


def _chaos(mode: str, backend: str, t_measure: float) -> tuple[tuple, Any]:
    """The chaos ensemble of Fig. 3f at Fig. 3's ``t_measure`` (10 s in --full), with the key of its settings."""
    key = (CHAOS_MEMBERS[mode], float(t_measure), check_backend(backend))
    return key, chaos_ensemble(HeliParams(), paper.CHAOS_Y0, CHAOS_MEMBERS[mode], t_measure, backend)


def file_free(mode: str, backend: str, t_measure: float) -> dict[str, Any]:
    """The analysis's computations that read no result file: the onset ensemble, E1's fold curves (continuation,
    8 s) and the chaos ensemble of Fig. 3f. ``helijax reproduce`` computes them in its second process while the
    sweeps run."""
    return {"onset": _onset(mode), "curves": fig6c_curves(), "chaos": _chaos(mode, backend, t_measure)}


def analyse(ctx: Context, paths: dict[str, str], cycles=None, early=None) -> None:
    """Compute every row and section from the result files (the figures drawn alongside).

    ``cycles``: a callable giving :func:`cycle_curves`'s result (``reproduce`` computes them in its second
    process while the sweeps run); default: computed here, by a thread beside the rows before theirs.
    ``early``: a callable giving :func:`file_free`'s result (computed there too); default: the onset ensemble and
    the fold curves by that thread, the chaos ensemble by the rows.
    """
    figures = _Figures(ctx, paths)
    pool = concurrent.futures.ThreadPoolExecutor(2)
    if cycles is None and ctx.mode != "smoke":
        cycles = pool.submit(cycle_curves, ctx.mode).result
    if early is None:
        # The two computations that read no file, started first by a thread beside the rows before theirs. XLA
        # releases the GIL while it runs, and the rows' own work is mostly single-threaded: a core was idle.
        onset = pool.submit(_onset, ctx.mode)
        curves = pool.submit(fig6c_curves)
        got = {"onset": onset.result, "curves": curves.result, "chaos": lambda: (None, None)}
    else:
        got = {k: (lambda k=k: early()[k]) for k in ("onset", "curves", "chaos")}
    try:
        _analyse(ctx, paths, figures, cycles, got)
    except BaseException:
        figures.close(kill=True)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    figures.close()


def _analyse(ctx: Context, paths: dict[str, str], figures: _Figures, cycles, early: dict) -> None:
    rows = ctx.rows
    # Equilibria (Sect. 3.2, 5).
    p1 = HeliParams()
    eq1 = find_equilibria(p1)
    r, E1 = equilibrium_rows(p1, "E1", paper.E1, paper.E1_DECIMALS, paper.E1_EIGENVALUES, eq=eq1)
    rows += r
    r, _ = equilibrium_rows(p1, "E2", paper.E2, paper.E2_DECIMALS, paper.E2_EIGENVALUES, eq=eq1)
    rows += r
    pc = HeliParams(**paper.SEC34, k=18.0, beta=paper.CONTROL_BETA)
    r, E3 = equilibrium_rows(pc, "E3", paper.E3, paper.E3_DECIMALS, t=float("inf"))
    rows += r

    # Fig. 3.
    ds = load(paths["fig3_modes"])
    sets = spectrum_settings(ds)
    t_measure = file_config(ds)["lyapunov"]["t_measure"]
    lam = ds.lyapunov.sel(run="sink").values
    se = ds.lyapunov_stderr.sel(run="sink").values
    rows.append(lyapunov_value_row("L1, sink from the origin (Sect. 3.2)", paper.L1_SINK, lam[0], se[0], sets,
                                   exact=float(exact_exponents(vector_field, E1, p1)[0])))
    lam = ds.lyapunov.sel(run="chaos").values
    se = ds.lyapunov_stderr.sel(run="chaos").values
    members = CHAOS_MEMBERS[ctx.mode]
    key, done = early["chaos"]()
    # computed beside the sweeps where its settings are this file's (a --reuse of another helijax's file may not be)
    if key != (members, float(t_measure), check_backend(ctx.backend)):
        key, done = _chaos(ctx.mode, ctx.backend, t_measure)
    m, m_se, scatter = done
    rows.append(lyapunov_value_row("L1, chaos from [-54, -0.7, 4, 2, 6] (Fig. 3f)", paper.L1_CHAOS, lam[0], se[0],
                                   sets, scatter=scatter))
    rows.append(Row("L1 of the chaotic attractor, ensemble", f"{paper.L1_CHAOS:g} (one run)",
                    _pm(m, m_se) + f" ({members} runs)",
                    f"{members} starts along the orbit, {t_measure:g} s each, {check_backend(ctx.backend)}",
                    "agrees" if abs(m - paper.L1_CHAOS) <= 2 * m_se else "differs",
                    "" if abs(m - paper.L1_CHAOS) <= 2 * m_se else
                    f"the printed value is one finite run: {abs(m - paper.L1_CHAOS) / m_se:.1f} ensemble s.e. "
                    f"from the mean, within one run's scatter ({scatter:.2f})"))
    ssum = float(np.sum(ds.lyapunov.sel(run="chaos").values))
    div = divergence(run_params(ds, "chaos"))
    rows.append(Row("sum of the spectrum = divergence -2/tau (Eq. 14)", f"{div:g} (exact)", f"{ssum:.8f}", sets,
                    "agrees" if abs(ssum - div) <= 2e-5 else "differs"))
    ctx.sections.append(("Fig. 3: sink and chaotic modes (Table 1)",
                         "Time series, Euler angles (Eq. 5) and 3-D portraits of the sink mode from the origin and "
                         "the chaotic mode from [-54, -0.7, 4, 2, 6].", figures.get(paths["fig3_modes"])))

    # Fig. 4.
    bs = load(paths["fig4_basin"])
    reg, att = bs.regime.values, bs.equilibrium.values
    frac = {"E1": np.mean(att == 0), "chaotic": np.mean(reg == R.CHAOTIC),
            "other attractor": np.mean((att < 0) & np.isin(reg, [R.SINK, R.PERIODIC, R.QUASI_PERIODIC])),
            "unbounded": np.mean(reg == R.UNBOUNDED),
            "diverged/undetermined": np.mean(np.isin(reg, [R.DIVERGED, R.UNDETERMINED]))}
    rows.append(Row("Fig. 4a basins (omega_x, omega_y in [-100, 100])", "sink basin + hidden chaotic basin",
                    ", ".join(f"{k} {100 * v:.0f}%" for k, v in frac.items()),
                    sweep_settings(bs),
                    "agrees" if frac["E1"] > 0 and frac["chaotic"] > 0 else "differs",
                    "" if frac["chaotic"] > 0 else "no chaotic basin found at this resolution"))
    tb = load(paths["fig4b_trajectories"])
    for (wx, wy), claim in paper.FIG4B.items():
        name = [r for r in tb.run.values if r.endswith(f"{int(wx)}_{int(wy)}".replace("-", "m"))][0]
        code = int(tb.regime.sel(run=name).values)
        got = R(code).name.lower() if code >= 0 else "not classified"
        l1 = float(tb.lyapunov.sel(run=name).values[0])
        rows.append(Row(f"Fig. 4b start ({wx:g}, {wy:g})", claim, f"{got} (L1 = {l1:.3f})",
                        spectrum_settings(tb), "agrees" if got == claim else "differs",
                        "" if got == claim else "computed regime differs"))
    # Issue 10: how mixed the basins are, stored by the sweep (outcome: the equilibrium reached, else the regime).
    sb, sbb = float(bs.basin_entropy.values), float(bs.boundary_basin_entropy.values)
    eps, nb = int(bs.basin_entropy.attrs["box_cells"]), int(bs.basin_boundary_boxes.values)
    fractal = " (> log 2: the boundary is fractal)" if sbb > math.log(2) else \
        " (<= log 2: no proof of a fractal boundary at this resolution)"
    ctx.sections.append(("Fig. 4: basins of E1 and of the hidden chaotic attractor",
                         "Each start in the (omega_x, omega_y) plane, with omega_z, a, b at E1, coloured by where "
                         "its orbit goes; the three trajectories of Fig. 4b. Basin entropy (Daza et al. 2016, boxes "
                         f"of {eps} x {eps} cells; outcomes: the equilibrium reached, else the regime): S_b = "
                         f"{sb:.3f}, boundary basin entropy S_bb = {sbb:.3f} over {nb} boundary boxes{fractal}.",
                         figures.get(paths["fig4_basin"]) + figures.get(paths["fig4b_trajectories"])))

    # Fig. 5.
    f5 = load(paths["fig5_onset"])
    run = str(f5.run.values[0])
    t = f5.time.values
    comp = list(f5.component.values)
    y = f5.trajectory.sel(run=run).values
    t_on, lo, hi = onset_time(t, y[:, comp.index("omega_x")], y[:, comp.index("omega_y")])
    ok = lo <= paper.ONSET_TIME <= hi or abs(t_on - paper.ONSET_TIME) <= 5.0
    rows.append(Row("chaos onset time, Sect. 3.4 from the origin", f"about {paper.ONSET_TIME:g} s",
                    f"{t_on:.1f} s (threshold x5..x20: {lo:.1f}..{hi:.1f} s)",
                    f"{trajectory_settings(f5)}; |(omega_x, omega_y)| above 10x its 10-60 s median",
                    "agrees" if ok else "differs", "" if ok else "onset outside the bracket"))
    onsets, osets = early["onset"]()
    rows.append(onset_ensemble_row(paper.ONSET_TIME, onsets, osets))
    wz0 = y[(t > 10) & (t < t_on - 5), comp.index("omega_z")] if np.isfinite(t_on) else y[:, 2]
    tt = t[(t > 10) & (t < t_on - 5)] if np.isfinite(t_on) else t
    drift = np.polyfit(tt, wz0, 1)[0] if len(tt) > 2 else float("nan")
    after = t > (t_on + 10.0 if np.isfinite(t_on) else 0.0)
    if not after.any():
        after = np.ones_like(t, dtype=bool)
    a_rng = (float(np.nanmin(y[after, comp.index("a")])), float(np.nanmax(y[after, comp.index("a")])))
    b_rng = (float(np.nanmin(y[after, comp.index("b")])), float(np.nanmax(y[after, comp.index("b")])))
    for nm, got, pr in (("a", a_rng, paper.FLAP_A_RANGE), ("b", b_rng, paper.FLAP_B_RANGE)):
        close = abs(got[0] - pr[0]) <= 0.1 * (pr[1] - pr[0]) and abs(got[1] - pr[1]) <= 0.1 * (pr[1] - pr[0])
        rows.append(Row(f"flapping range of {nm} in chaos (Fig. 5d)", f"[{pr[0]:g}, {pr[1]:g}] rad",
                        f"[{got[0]:.2f}, {got[1]:.2f}] rad", f"after onset + 10 s to {t[-1]:.0f} s",
                        "agrees" if close else "differs", "" if close else "endpoints differ by > 10% of the range"))
    lam = f5.lyapunov.sel(run=run).values
    se = f5.lyapunov_stderr.sel(run=run).values
    rows.append(lyapunov_value_row("L1 of the Sect. 3.4 attractor", paper.L1_SEC34, lam[0], se[0],
                                   spectrum_settings(f5)))
    ctx.sections.append(("Fig. 5: chaos after a quiet start (I_x=0.29, I_y=0.233, I_z=0.236)",
                         f"Detected onset {t_on:.1f} s. Before it, omega_z drifts at {drift:.3f} rad/s^2 (no yaw "
                         f"damping, l_t T_t != Q_m cos a cos b) while omega_x, omega_y stay small: the slow spin-up "
                         f"carries the orbit into the region where the near-origin state is unstable. Over "
                         f"{len(onsets)} orbits from within 1e-3 of the origin the onset is "
                         + (f"{np.nanmedian(onsets):.1f} s (median), from {np.nanmin(onsets):.1f} to "
                            f"{np.nanmax(onsets):.1f} s" if np.isfinite(onsets).any() else "never reached")
                         + f" ({int(np.isfinite(onsets).sum())} rise): the spin-up, not the start, sets it.",
                         figures.get(paths["fig5_onset"]) + _onset_figure(ctx, onsets)))

    # Fig. 6a/6b.
    for key, claim_sets, label in (("fig6a_Iz", ((paper.IZ_CHAOS, {"chaotic"}, "chaotic I_z interval (Fig. 6a)"),
                                                  (paper.IZ_ZERO_L1, {"periodic", "quasi_periodic"},
                                                   "L1 = 0 I_z interval (Fig. 6a)")), "I_z"),
                                   ("fig6b_Iy", ((paper.IY_CHAOS, {"chaotic"}, "chaotic I_y interval (Fig. 6b)"),
                                                 (paper.IY_PERIODIC, {"periodic", "quasi_periodic"},
                                                  "periodic I_y interval (Fig. 6b)")), "I_y")):
        ds = load(paths[key])
        x = ds[label].values
        sets = sweep_settings(ds)
        fkey = key.split("_")[0] + "_fractions"
        fr = load(paths[fkey]) if fkey in paths else None
        covered = window_fraction_rows(fr, claim_sets, label) if fr is not None else {}
        for printed, names, claim in claim_sets:
            # One orbit per point only where no ensemble grid point lies in the window.
            rows.append(covered.get(claim) or interval_row(claim, printed, x, ds.regime.values, names, sets))
        rows.append(stable_claim_row(f"{label} outside those intervals (Sect. 4)", x, ds.regime.values,
                                     ds.omega_growth.values, [c[0] for c in claim_sets], sets))
        if "outside" in covered:
            rows.append(covered["outside"])
        iv = regime_intervals(x, ds.regime.values)
        ctx.sections.append((f"Fig. 6{'a' if label == 'I_z' else 'b'}: spectrum versus {label}",
                             "Regime intervals (one orbit per point): "
                             + "; ".join(f"{r} [{a:.4f}, {b:.4f}]" for r, a, b, _ in iv)
                             + ("" if fr is None else f". With ensembles ({FR.ensemble_text(fr)}): the share of "
                                "each regime per point, with its Wilson 95 % band"
                                + (f"; {FR.attractor_text(fr)}" if FR.attractor_text(fr) else "") + "."),
                             figures.get(paths[key]) + ([] if fr is None else figures.get(paths[fkey]))))

    # Fig. 6c/6d.
    mp = load(paths["fig6c_inertia_map"])
    reg = mp.regime.values
    counts = {R(c).name.lower(): float(np.mean(reg == c)) for c in np.unique(reg[reg >= 0])}
    share = ", ".join(f"{k} {100 * v:.0f}%" for k, v in counts.items())
    n_unb = counts.get("unbounded", 0.0)
    rows.append(Row("Fig. 6c map: regimes over (I_y, I_z) in [0.01, 1]^2",
                    "chaotic (red), periodic/quasi-periodic (yellow, green), stable (blue)", share,
                    sweep_settings(mp),
                    "differs" if n_unb > 0 else "agrees",
                    f"{100 * n_unb:.0f}% of the map is an unbounded yaw spin-up, a regime the paper does not name "
                    "(its L1 is ~0 or slightly negative)" if n_unb > 0 else ""))
    fm = load(paths["fig6c_fractions"]) if "fig6c_fractions" in paths else None
    if fm is not None:
        rows += map_fraction_rows(fm)
    for name, ((iy, iz), claim, _, _) in paper.FIG6D.items():
        if fm is not None:
            continue  # the ensemble map's cell rows replace them
        i = int(np.argmin(np.abs(mp.I_y.values - iy)))
        j = int(np.argmin(np.abs(mp.I_z.values - iz)))
        code = int(reg[i, j])
        got = R(code).name.lower() if code >= 0 else "not computed"
        rows.append(Row(f"Fig. 6c map at ({iy}, {iz})", claim,
                        f"{got} at the nearest grid point ({mp.I_y.values[i]:.3f}, {mp.I_z.values[j]:.3f})",
                        "the map's settings", "agrees" if got == claim else "differs",
                        "" if got == claim else "see the Fig. 6d row at the exact point"))
    ctx.sections.append(("Fig. 6c: the (I_y, I_z) map at I_x = 0.29",
                         "Share of the map (one orbit per point): "
                         + ", ".join(f"{k} {100 * v:.1f}%" for k, v in counts.items())
                         + ("" if fm is None else f". With ensembles ({FR.ensemble_text(fm)}): the chaotic share "
                            "per cell (dots: cells whose 95 % interval contains 1/2) and, where the file has it, "
                            "the number of attractors found"
                            + (f" ({FR.attractor_text(fm)})" if FR.attractor_text(fm) else "") + "."),
                         figures.get(paths["fig6c_inertia_map"])
                         + ([] if fm is None else figures.get(paths["fig6c_fractions"]))))
    from .bifurcation import add_bifurcation_rows  # issue 13: which bifurcations bound the sink region

    add_bifurcation_rows(ctx, paths["fig6c_inertia_map"], Row, cycles, curves=early["curves"])
    from .evidence import add_evidence_rows  # issue 15: what Fig. 6c's quasi-periodic region is

    add_evidence_rows(ctx, Row, mp, sweep_settings(mp))
    if "regime_evidence" in mp:  # issue 22: the same points re-decided by the Floquet multipliers
        from .floquet import add_floquet_rows

        add_floquet_rows(ctx, Row, mp, sweep_settings(mp))
    d6 = load(paths["fig6d_points"])
    sets = spectrum_settings(d6)
    t_measure = file_config(d6)["lyapunov"]["t_measure"]
    one_orbit = []
    if "fig6d_fractions" in paths:  # issue 10: the ensemble rows judge the points; one orbit is a sample
        rows += point_fraction_rows(load(paths["fig6d_fractions"]))
    for name, ((iy, iz), claim, l1p, l2p) in paper.FIG6D.items():
        code = int(d6.regime.sel(run=name).values)
        got = R(code).name.lower() if code >= 0 else "not classified"
        if "fig6d_fractions" in paths:
            lam1 = d6.lyapunov.sel(run=name).values
            one_orbit.append(f"({iy}, {iz}): {got}, L1 {lam1[0]:.3f}, L2 {lam1[1]:.3f}")
            continue
        lam = d6.lyapunov.sel(run=name).values
        se = d6.lyapunov_stderr.sel(run=name).values
        band = np.asarray(zero_band(jnp.asarray(se), t_measure))
        rows.append(Row(f"Fig. 6d point ({iy}, {iz}) regime", claim, got, sets,
                        "agrees" if got == claim else "differs", "" if got == claim else "computed regime differs"))
        exact = None
        if got == "sink":  # the exponents of a sink are its eigenvalues' real parts
            exact = exact_exponents(vector_field, d6.trajectory.sel(run=name).values[-1, :5], run_params(d6, name),
                                    tol=1e-6)
        for i, pv in ((0, l1p), (1, l2p)):
            if exact is not None:
                rows.append(lyapunov_value_row(f"Fig. 6d point ({iy}, {iz}) L{i + 1}", pv, lam[i], se[i], sets,
                                               exact=float(exact[i])))
                continue
            ok = abs(lam[i] - pv) <= max(2 * se[i], band[i] if pv == 0.0 else 0.0)
            rows.append(Row(f"Fig. 6d point ({iy}, {iz}) L{i + 1}", f"{pv:g}", _pm(lam[i], se[i]), sets,
                            "agrees" if ok else "differs",
                            "" if ok else f"{abs(lam[i] - pv) / max(se[i], 1e-12):.1f} s.e. away"))
    ctx.sections.append(("Fig. 6d: the four marked points",
                         "" if not one_orbit else "The ensemble rows judge the points. The one Dopri8 orbit from "
                         "the origin (its RK4 spectrum after 500 s), a sample that can change attractor with the "
                         "arithmetic: " + "; ".join(one_orbit) + ".",
                         # The ensemble's file is a 4 x 4 product of irregular coordinates: a map of it would
                         # stretch the marked cells over their neighbours, so its numbers are in the rows only.
                         figures.get(paths["fig6d_points"])))

    # Fig. 7.
    f7 = load(paths["fig7_control"])
    one_orbit7 = []  # with the ensemble, the one orbit per gain is a sample: described, not judged (issue 10)
    for name, claim in (("k7", paper.CONTROL_K7), ("k18", paper.CONTROL_K18)):
        code = int(f7.regime.sel(run=name).values)
        got = R(code).name.lower() if code >= 0 else "not classified"
        end = f7.trajectory.sel(run=name).values[-1, :5]
        if claim == "E3":
            dist = float(np.linalg.norm(end - E3))
            got_s = f"{got}, final state {np.round(end, 4).tolist()} ({'at' if dist < 1e-3 else 'not at'} E3)"
            ok = got == "sink" and dist < 1e-3
        else:
            got_s, ok = got, got == claim
        if "fig7_control_probability" in paths:
            one_orbit7.append(f"k = {name[1:]}: {got_s}")
            continue
        rows.append(Row(f"control k = {name[1:]}, on at 200 s (Fig. 7)", claim, got_s,
                        f"{trajectory_settings(f7)}; {spectrum_settings(f7)}", "agrees" if ok else "differs",
                        "" if ok else "outcome differs for this switch-on time"))
    sw = load(paths["fig7_switch_on"])
    labels = sw.equilibrium.attrs.get("flag_meanings", "").split()[1:]
    states = json.loads(sw.attrs.get("equilibrium_states_json", "{}"))
    e3_label = min(states, key=lambda k: np.linalg.norm(np.asarray(states[k]) - E3)) if states else None
    switch_text = []  # one orbit per switch-on time: described, not judged (the outcome flips with rounding)
    for ki, kval in enumerate(sw.k.values):
        reg = sw.regime.values[ki]
        att = sw.equilibrium.values[ki]
        parts = [f"{R(c).name.lower()} {np.sum(reg == c)}" for c in np.unique(reg)]
        extra = f"; reach E3: {int(np.sum(att == labels.index(e3_label)))}" if e3_label is not None else ""
        switch_text.append(f"k = {kval:g}: " + ", ".join(parts) + extra + f" of {len(reg)}")
    prob_text = []
    if "fig7_control_probability" in paths:
        cp = load(paths["fig7_control_probability"])
        r, prob_text = control_fraction_rows(cp, E3)
        rows += r
    ctx.sections.append(("Fig. 7: the single tanh feedback of Eq. 19",
                         "Trajectories with the control switched on at 200 s"
                         + (" (one orbit per gain, a sample that can change attractor with the arithmetic: "
                            + "; ".join(one_orbit7) + ")" if one_orbit7 else "")
                         + ", and the outcome over switch-on times "
                         "(one orbit each: " + "; ".join(switch_text) + ")."
                         + ("" if not prob_text else " The chance of each outcome (a known stable equilibrium "
                            "reached, else the regime), over switch-on times and members, with 95 % intervals: "
                            + "; ".join(prob_text) + "."),
                         figures.get(paths["fig7_control"]) + figures.get(paths["fig7_switch_on"])
                         + ([] if "fig7_control_probability" not in paths
                            else figures.get(paths["fig7_control_probability"]))))


def render(ctx: Context) -> str:
    from .._sweep.provenance import provenance

    prov = provenance()
    n_ok = sum(r.verdict == "agrees" for r in ctx.rows)
    n_un = sum(r.verdict == "unresolved" for r in ctx.rows)
    n_mx = sum(r.verdict == "mixed" for r in ctx.rows)
    lines = [
        "# helijax reproduction report",
        "",
        f"Mode: **{ctx.mode}**, Lyapunov backend {check_backend(ctx.backend)}"
        + ("" if ctx.backend != "auto" else " (auto)") + f". Machine: {platform.processor() or platform.machine()}, "
        f"{prov['device_count']} {prov['device_kind']} device(s). helijax {prov['helijax_version']} "
        f"({prov['git_revision']}), jax {prov['jax_version']}. Total wall time {ctx.timings.get('total', 0):.0f} s"
        + (f" (the results of {', '.join(ctx.reused)} were computed by an earlier run and reused)."
           if ctx.reused else "."),
        "",
        f"{n_ok} of {len(ctx.rows)} checked claims agree, {len(ctx.rows) - n_ok - n_un - n_mx} differ"
        + (f", {n_mx} are mixed (an ensemble's 95 % interval straddles the claim's threshold, or a printed "
           "run lies between an attractor's tolerance bounds)" if n_mx else "")
        + (f", {n_un} could not be resolved" if n_un else "") + ". Every value below is computed by this run; "
        "uncertainties are one standard error (block means, see docs/explanations/verdicts.md); p [low, high] is a probability over an "
        "ensemble of M initial states with its Wilson 95 % interval. A verdict is a rule applied to these "
        "numbers (helijax/_report/verdicts.py; docs/explanations/verdicts.md), never a judgement "
        "made to match the paper.",
        "",
        "| claim | paper | helijax | settings | verdict | reason |",
        "|---|---|---|---|---|---|",
    ]
    esc = lambda s: str(s).replace("|", "\\|")
    for r in ctx.rows:
        lines.append(f"| {esc(r.claim)} | {esc(r.paper)} | {esc(r.helijax)} | {esc(r.settings)} | "
                     f"**{r.verdict}** | {esc(r.reason)} |")
    for title, text, figs in ctx.sections:
        lines += ["", f"## {title}", ""]
        if text:
            lines += [text, ""]
        for fpath in figs:
            cap = Path(fpath).stem.replace("_", " ")
            lines += [f"![{cap}]({fpath})", ""]
    from .jobs import SIDE_JOBS

    beside = {s[:-3] for s in SIDE_JOBS}
    lines += ["", "## Run times", ""] + [f"- {k}: {v:.1f} s" + (" (a second process, beside the sweeps)" if k in beside
                                                                 else "") for k, v in ctx.timings.items()]
    return "\n".join(lines) + "\n"
