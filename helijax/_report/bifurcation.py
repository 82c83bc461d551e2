"""Which bifurcations bound the stable hover of Fig. 6c and the sink intervals of Sect. 4.

The stable equilibrium E1 at a seed inside the map's sink region is continued
in I_z both ways; each end event (a fold or a Hopf point) is continued in
I_y, giving the curves that bound E1's stability region in the (I_y, I_z)
plane at I_x = 0.29. The map's sink/non-sink border (a Lyapunov
classification of the orbit from the origin) is then compared with those
curves cell by cell: a bifurcation curve can only explain a border where
the border is a loss of E1, not where the orbit from the origin merely
misses E1's basin.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np

from .._bifurcation.continuation import Branch, Curve, continue_curve, continue_equilibrium
from .._equilibria import find_equilibria
from .._model import HeliParams, vector_field
from .._analysis.regimes import Regime

IX = 0.29
SEED = (0.55, 0.5)
BOX = ((0.01, 1.0), (0.01, 1.0))
#: Settings of the one-parameter branches. Past its folds the branch (then the
#: saddle E2) runs on to yaw rates of thousands of rad/s; it is cut at 200.
BRANCH_KW = dict(ds=0.01, ds_max=0.5, max_steps=1500, max_norm=200.0)


def seed_equilibrium(iy: float, iz: float, ix: float = IX) -> np.ndarray:
    """E1: the stable equilibrium at (I_x, I_y, I_z), the one nearest the origin if several."""
    eq = find_equilibria(HeliParams(I_x=ix, I_y=iy, I_z=iz), n_starts=256)
    st = np.asarray(eq.stable())
    if not len(st):
        raise ValueError(f"no stable equilibrium at I_x={ix}, I_y={iy}, I_z={iz} to continue")
    return st[0]


def stable_branches(iy: float, iz: float, ix: float = IX, box=BOX) -> list[Branch]:
    """E1 at (I_y, I_z) continued in I_z down to box[1][0] and up to box[1][1]."""
    p = HeliParams(I_x=ix, I_y=iy, I_z=iz)
    y0 = seed_equilibrium(iy, iz, ix)
    return [continue_equilibrium(vector_field, y0, p, "I_z", (iz, end), **BRANCH_KW) for end in box[1]]


def end_reason(b: Branch) -> tuple[str, Any]:
    """Why E1's stable run ends along the branch: the event at its edge, or the branch's own end."""
    st = np.asarray(b.stable)
    if st.all():
        return f"still stable where the branch ends ({b.end})", None
    k = int(np.argmin(st))  # first unstable point
    for e in b.events:
        if e.index == k - 1:
            what = {"fold": "fold (saddle-node: E1 meets the saddle E2 and both vanish)",
                    "hopf": f"Hopf point ({e.criticality}, l1 = {e.coefficient:.3g})",
                    "branch_point": "branch point"}[e.kind]
            return what, e
    return "loses stability between two branch points without a detected event", None


def fig6c_curves(seed=SEED, ix: float = IX, box=BOX) -> tuple[list[Branch], list[Curve]]:
    """The curves bounding E1's stability in the (I_y, I_z) plane: each end event continued in I_y both ways."""
    branches = stable_branches(*seed, ix=ix, box=box)
    curves = []
    for b in branches:
        _, e = end_reason(b)
        if e is None or not e.refined:
            continue
        p = HeliParams(I_x=ix, I_y=seed[0], I_z=e.parameter)
        for end in box[0]:
            curves.append(continue_curve(vector_field, e, p, ("I_y", "I_z"), (seed[0], end), free=0, box=box))
    return branches, curves


def _point_segment_distance(P: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Distance of each point in P (k, 2) to the nearest of the segments A[i]-B[i] (m, 2)."""
    d = B - A
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
    t = np.clip(((P[:, None, :] - A[None]) * d[None]).sum(-1) / L2[None], 0.0, 1.0)
    C = A[None] + t[..., None] * d[None]
    return np.sqrt(((P[:, None, :] - C) ** 2).sum(-1)).min(axis=1)


def border_agreement(iy: np.ndarray, iz: np.ndarray, regime: np.ndarray, curves: list) -> dict[str, Any]:
    """Compare a map's sink/non-sink border with the curves, in grid cells.

    A border cell is a computed cell whose sink-ness differs from one of its
    four computed neighbours. Its distance to the curves is measured in units
    of the grid spacing (per axis); ``within`` counts the border cells at
    most one cell away. ``isolated`` counts far cells that differ from all
    their neighbours: single-cell specks, not a border any curve could draw.
    """
    reg = np.asarray(regime)
    sink = reg == int(Regime.SINK)
    valid = reg >= 0
    border = np.zeros_like(sink)
    differs_all = np.ones_like(sink)
    for ax in (0, 1):
        for sh in (1, -1):
            nb_sink = np.roll(sink, sh, axis=ax)
            nb_valid = np.roll(valid, sh, axis=ax)
            edge = np.zeros_like(sink)
            idx = [slice(None)] * 2
            idx[ax] = 0 if sh == 1 else -1
            edge[tuple(idx)] = True
            ok = nb_valid & ~edge & valid
            border |= ok & (nb_sink != sink)
            differs_all &= ~ok | (nb_sink != sink)
    dy, dz = float(np.mean(np.diff(iy))), float(np.mean(np.diff(iz)))
    I, J = np.nonzero(border)
    P = np.stack([iy[I] / dy, iz[J] / dz], 1)
    segs = [(np.asarray(c["points"] if isinstance(c, dict) else c.points) / [dy, dz]) for c in curves]
    A = np.concatenate([s[:-1] for s in segs if len(s) > 1])
    B = np.concatenate([s[1:] for s in segs if len(s) > 1])
    dist = np.concatenate([_point_segment_distance(P[k:k + 512], A, B) for k in range(0, len(P), 512)]) \
        if len(P) else np.zeros(0)
    far = dist > 1.0
    iso = differs_all[I, J] & far
    # Cells of a small connected patch of one kind (sink or not) inside the other, and their neighbours,
    # are specks: single orbits that went elsewhere, not a border a curve of equilibria could draw.
    small = _small_components(sink, valid, SPECK_CELLS)
    near_small = small.copy()
    for ax in (0, 1):
        for sh in (1, -1):
            near_small |= np.roll(small, sh, axis=ax)
    speck = near_small[I, J]
    main = ~speck
    return {"n_border": int(len(P)), "within": int(np.sum(~far)), "fraction": float(np.mean(~far)) if len(P) else 1.0,
            "isolated": int(np.sum(iso)), "n_speck_border": int(np.sum(speck)),
            "n_main": int(np.sum(main)), "main_within": int(np.sum(main & ~far)),
            "main_fraction": float(np.mean(~far[main])) if main.any() else 1.0,
            "n_specks": int(_count_components(small)),
            "speck_cells": [(float(iy[i]), float(iz[j])) for i, j in zip(*np.nonzero(small))],
            "main_far_cells": [(float(iy[i]), float(iz[j]), Regime(int(reg[i, j])).name.lower(), float(dd))
                               for i, j, dd, f, m in zip(I, J, dist, far, main) if f and m],
            "far_cells": [(float(iy[i]), float(iz[j]), Regime(int(reg[i, j])).name.lower(), float(dd))
                          for i, j, dd, f in zip(I, J, dist, far) if f],
            "distance": dist, "cells": (I, J), "spacing": (dy, dz)}


#: A connected patch (4-neighbour) of at most this many cells is a speck.
SPECK_CELLS = 8


def _components(mask: np.ndarray) -> np.ndarray:
    """4-connected component labels of a boolean grid (0 outside the mask)."""
    lab = np.zeros(mask.shape, int)
    n = 0
    for start in zip(*np.nonzero(mask)):
        if lab[start]:
            continue
        n += 1
        stack = [start]
        lab[start] = n
        while stack:
            i, j = stack.pop()
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < mask.shape[0] and 0 <= b < mask.shape[1] and mask[a, b] and not lab[a, b]:
                    lab[a, b] = n
                    stack.append((a, b))
    return lab


def _small_components(sink: np.ndarray, valid: np.ndarray, max_cells: int) -> np.ndarray:
    """Cells in a sink or non-sink component of at most ``max_cells`` cells."""
    out = np.zeros(sink.shape, bool)
    for m in (sink & valid, ~sink & valid):
        lab = _components(m)
        sizes = np.bincount(lab.ravel())
        out |= (lab > 0) & (sizes[lab] <= max_cells)
    return out


def _count_components(mask: np.ndarray) -> int:
    return int(_components(mask).max())


def column_sink_interval(iy: np.ndarray, iz: np.ndarray, regime: np.ndarray, y: float, z: float):
    """The map's sink run in the column nearest I_y = y that contains (or is nearest) I_z = z, or None."""
    i = int(np.argmin(np.abs(iy - y)))
    col = np.asarray(regime)[i] == int(Regime.SINK)
    j = int(np.argmin(np.abs(iz - z)))
    if not col[j]:
        return float(iy[i]), None
    lo = j
    while lo > 0 and col[lo - 1]:
        lo -= 1
    hi = j
    while hi < len(col) - 1 and col[hi + 1]:
        hi += 1
    return float(iy[i]), (float(iz[lo]), float(iz[hi]))


def overlay_figure(map_ds, curves: list, path: str, agreement: dict | None = None) -> str:
    """The regime map with the curves over it (and the far border cells marked), saved as PNG."""
    import matplotlib.pyplot as plt

    from ..plot import draw_curves, regime_map

    fig = regime_map(map_ds)
    ax = fig.axes[0]
    draw_curves(ax, curves, "I_y", "I_z")
    cyc = any(getattr(c, "kind", None) in ("neimark_sacker", "cycle_fold", "period_doubling") for c in curves)
    ax.set_title(f"Regime map ({map_ds.sizes['I_y']} x {map_ds.sizes['I_z']}, from the origin) and the fold curves "
                 f"of E1\nat I_x = {IX}: E1 is stable between them" + ("; curves of the slow cycles' bifurcations"
                                                                      if cyc else ""))
    if agreement is not None:
        from ..plot import _legend

        new = []
        for cells, style, label in (
                (agreement["speck_cells"], dict(marker="o", markerfacecolor="none", markeredgecolor="white",
                                                markersize=5, mew=0.9), "sink speck (a far equilibrium)"),
                (agreement["main_far_cells"], dict(marker="X", markerfacecolor="white", markeredgecolor="black",
                                                   markersize=6, mew=0.6), "border cell > 1 cell from a curve")):
            if len(cells):
                xy = np.asarray([c[:2] for c in cells])
                (ln,) = ax.plot(xy[:, 0], xy[:, 1], linestyle="none", zorder=6, label=label, **style)
                new.append(ln)
        if new:
            leg = ax.get_legend()
            if new[0].get_label().startswith("sink speck"):
                new[0] = ax.plot([], [], linestyle="none", marker="o", markerfacecolor="none", markeredgecolor="k",
                                 markersize=5, label=new[0].get_label())[0]  # visible on the legend's white
            _legend(ax, list(leg.legend_handles) + new, leg.get_title().get_text())
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def add_bifurcation_rows(ctx, map_path: str, row_cls, cycles=None, curves=None) -> None:
    """Append the bifurcation rows and the overlay figure to a report context (the ``helijax reproduce`` hook).

    ``cycles``: a callable giving :func:`cycle_curves`'s result, e.g. a future's ``result`` when the
    report computed them alongside its other rows (default: computed here); ``curves`` likewise for
    :func:`fig6c_curves`'s.

    In the test suite's "smoke" mode the second I_y branch is skipped and the
    Sect. 4 lines are probed at 2 points each with fewer Newton starts.
    """
    from .._bifurcation.continuation import save_curves
    from .._store import load

    mp = load(map_path)
    iy, iz, reg = mp.I_y.values, mp.I_z.values, mp.regime.transpose("I_y", "I_z").values
    branches, curves = curves() if curves is not None else fig6c_curves()
    light = ctx.mode == "smoke"
    fs = mp.final_state.transpose("I_y", "I_z", "state").values if "final_state" in mp else None
    rows = bifurcation_rows(iy, iz, reg, branches, curves, row_cls, f"{len(iy)}x{len(iz)} map",
                            extra_iy=() if light else (0.8,), n_line=2 if light else 7,
                            n_starts=64 if light else 256, final_state=fs)
    cyc = []
    if not light:  # issue 22: the cycles' curves and the Fig. 6a line (smoke runs skip them: minutes of shooting)
        import time

        t = time.perf_counter()
        cc = cycles() if cycles is not None else cycle_curves(ctx.mode)
        cyc = cc["curves"]
        rows += cycle_rows(iy, iz, reg, cc, row_cls, f"{len(iy)}x{len(iz)} map, regimes from the exponents")
        # With the curves from the second process this is only the wait for them (about 0 s when it finished first).
        ctx.timings["cycle curves (waited for)" if cycles is not None else "cycle_curves"] = time.perf_counter() - t
    save_curves(str(ctx.data / "fig6c_curves.h5"), curves + cyc, {"I_x": IX, "seed": list(SEED)})
    ctx.rows.extend(adaptive_border_rows(rows, mp))
    agr = border_agreement(iy, iz, reg, curves)
    try:
        png = overlay_figure(mp, curves + cyc, str(ctx.figs / "fig6c_regime_map_curves.png"), agr)
    except ImportError as exc:  # matplotlib missing: the rows are still written
        print(f"helijax: no bifurcation figure ({exc})", file=sys.stderr)
        return
    ctx.sections.append(("Fig. 6c: bifurcation curves over the regime map",
                         "Fold curves of E1 (continued in I_y from the folds of E1's I_z branch at I_y = "
                         f"{SEED[0]})"
                         + (f"; the Neimark-Sacker and fold-of-cycles curves of the slow cycle at {CYCLE_SEED} "
                            "(continue_cycle_curve)" if cyc else "")
                         + ". Circles: sink specks (orbits that ended on equilibria far from the hover); "
                         "crosses: border cells of the sink region more than one grid cell from a fold curve of E1.",
                         [os.path.relpath(png, ctx.out)]))


#: The rows whose share counts every border cell of a region, specks included (``adaptive_border_rows``).
SPECK_COUNTING = ("Fig. 6c: the map's sink/non-sink border cells within one cell of the fold curves",
                  "Fig. 6c: the cycle fold curve", "Fig. 6c: the neimark sacker curve")


def adaptive_border_rows(rows: list, mp) -> list:
    """The rows as they stand on a brute-force map; on an adaptive one (issue 27), the rows of
    :data:`SPECK_COUNTING` cannot agree.

    Refinement resolves the border between regions to the cell, but a speck (an island of a few cells) inside a
    uniform block is computed only where the coarse grid or the guard's sample hits it; the rest inherit the
    block's label. A missed speck's border cells, mostly far from the curves, are absent from the share, so an
    "agrees" may be the adaptive map's artefact: it becomes "unresolved", with the reason. A "differs" is kept
    (the missed cells would lower the share further unless they lay on the curves). Measured 2026-12-21 with
    the full reproduction: the brute-force 200 x 200 map had 669 sink-border cells (83.4 % within one cell),
    the adaptive one 597 (93.5 %); the wedge's lower border 67 against 52 cells.
    """
    import dataclasses

    computed = np.asarray(mp.computed.values) if "computed" in mp else None
    if computed is None or bool(computed.all()):
        return rows
    n, total = int(computed.sum()), int(computed.size)
    guard = mp.attrs.get("adaptive_guard_mismatches"), mp.attrs.get("adaptive_guard_points")
    note = (f"adaptive map ({n} of {total} points computed; its guard found {guard[0]} mismatches in {guard[1]} "
            "inherited cells): specks inside uniform blocks that neither its coarse grid nor its guard sampled are "
            "missing, and their border cells would count against this share")
    out = []
    for r in rows:
        if r.claim.startswith(SPECK_COUNTING) and r.verdict == "agrees":
            r = dataclasses.replace(r, verdict="unresolved", reason=f"{note}; a brute-force map decides it"
                                    + (f". {r.reason}" if r.reason else ""))
        elif r.claim.startswith(SPECK_COUNTING):
            r = dataclasses.replace(r, reason=f"{r.reason}; {note}" if r.reason else note)
        out.append(r)
    return out


def curve_margin(c, ix: float = IX) -> float:
    """The largest real part of the four eigenvalues other than the fold's zero one, over a fold curve's points.

    Negative means E1 is a stable node-focus right up to the curve all along:
    the fold curve is where E1's stability ends, with no other crossing.
    """
    import jax

    from .._bifurcation.continuation import _set

    pts, U = np.asarray(c.points), np.asarray(c.states)
    base = HeliParams(I_x=ix)
    jac = jax.jit(jax.vmap(lambda u, y, z: jax.jacfwd(
        lambda v: vector_field(0.0, v, _set(_set(base, "I_y", y), "I_z", z)))(u)))
    re = np.sort(np.linalg.eigvals(np.asarray(jac(U, pts[:, 0], pts[:, 1]))).real, axis=1)
    return float(re[:, -2].max())


def _curve_summary(curves: list) -> str:
    parts = []
    for c in curves:
        pts = np.asarray(c.points)
        if c.end == "box":
            pts = pts[:-1]  # the last point inside the map
        parts.append(f"{c.kind} from ({pts[0, 0]:.3f}, {pts[0, 1]:.4f}) to ({pts[-1, 0]:.4f}, {pts[-1, 1]:.4f}) "
                     f"[{c.end}]")
    return "; ".join(parts)


def bifurcation_rows(iy, iz, reg, branches, curves, row_cls, map_label: str, extra_iy=(0.8,), n_line: int = 7,
                     n_starts: int = 256, final_state=None) -> list:
    """Report rows: what ends E1's stability along I_z, where the curves run, whether the map's border is on them."""
    rows = []
    settings = "pseudo-arclength (jaxcont engine), events by helijax test functions, |f| < 1e-10 along branches"
    dy, dz = float(np.mean(np.diff(iy))), float(np.mean(np.diff(iz)))
    for y, bs in [(SEED[0], branches)] + [(y, stable_branches(y, SEED[1])) for y in extra_iy]:
        (lo_why, lo_e), (hi_why, hi_e) = end_reason(bs[0]), end_reason(bs[1])
        lo = bs[0].stability_interval()[0]
        hi = bs[1].stability_interval()[1]
        col_y, mint = column_sink_interval(iy, iz, reg, y, SEED[1])
        zc = _curve_values(curves, col_y)
        # The map's first and last sink cells lie within one step inside the fold curves at that column.
        ok = mint is not None and len(zc) >= 2 and abs(mint[0] - zc[0]) <= dz and abs(mint[1] - zc[-1]) <= dz
        mtxt = (f"map column I_y = {col_y:.4f}: sink cells from {mint[0]:.4f} to {mint[1]:.4f}; the fold curves "
                f"there: {', '.join(f'{v:.4f}' for v in zc)}") if mint else \
            f"map column I_y = {col_y:.4f}: no sink at I_z = {SEED[1]}"
        rows.append(row_cls(f"E1 along I_z at I_x = {IX}, I_y = {y}: stability interval and its ends",
                            "stable (blue) band of Fig. 6c",
                            f"stable on [{lo:.5f}, {hi:.5f}]; below: {lo_why}; above: {hi_why}. {mtxt}",
                            settings + f"; {map_label}, grid step {dz:.4f}", "agrees" if ok else "differs",
                            "" if ok else "the map's sink run ends more than one grid step from a fold curve"))
    agr = border_agreement(iy, iz, reg, curves)
    rows.append(row_cls("Fig. 6c: what bounds the stable-hover (sink) region",
                        "blue area: stable (no mechanism named)",
                        "two fold curves of E1 (E1 meets the saddle E2): " + _curve_summary(curves)
                        + "; they close toward I_y = I_x = 0.29, where |E1| grows without bound. Along them the "
                        f"other four eigenvalues keep Re <= {max(curve_margin(c) for c in curves):.4f}: no Hopf "
                        "point, E1 is stable up to the folds",
                        settings, "agrees" if agr["main_fraction"] >= 0.9 else "differs",
                        f"{100 * agr['main_fraction']:.1f}% of the {agr['n_main']} border cells of the map's sink "
                        "region (specks excluded) lie within one grid cell of a fold curve"
                        + (_far_text(agr["main_far_cells"], curves) if agr["main_far_cells"] else "")))
    speck_text = ""
    if agr["n_specks"]:
        speck_text = f"; the rest border {agr['n_specks']} specks of at most {SPECK_CELLS} cells"
        if final_state is not None:
            sp = _speck_states(iy, iz, reg, final_state, agr)
            if sp:
                speck_text += (f" ({sp['n_sink']} sink cells, every one an orbit that ended on an equilibrium "
                               f"(max|f| <= {sp['max_f']:.0e}) with a flapping angle |a| or |b| of {sp['min_ab']:.1f} to "
                               f"{sp['max_ab']:.0f} rad and |omega| up to {sp['max_w']:.0f} rad/s: copies of the "
                               "equilibria far from the hover, which no bifurcation of E1 bounds)")
    rows.append(row_cls("Fig. 6c: the map's sink/non-sink border cells within one cell of the fold curves",
                        "(the issue's test: >= 90%)",
                        f"{100 * agr['fraction']:.1f}% of {agr['n_border']} border cells ({agr['within']})",
                        f"{map_label}; distance in grid steps to the curves' polylines",
                        "agrees" if agr["fraction"] >= 0.9 else "differs",
                        f"{agr['main_within']} of the {agr['n_main']} cells on the sink region's border are within "
                        f"one cell" + speck_text))
    for claim, line, fixed, vals in (("Sect. 4 (1): sink for I_z outside [0.0014, 0.018] and [0.231, 0.245] "
                                      "(I_y = 0.233)", "I_z", ("I_y", 0.233), np.array([0.03, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9])),
                                     ("Sect. 4 (2): stable for I_y > 0.236 (I_z = 0.236)", "I_y", ("I_z", 0.236),
                                      np.linspace(0.3, 1.0, 7))):
        vals = vals[np.linspace(0, len(vals) - 1, n_line).round().astype(int)]
        e1, far, regimes = 0, [], []
        for v in vals:
            kw = {fixed[0]: fixed[1], line: float(v)}
            y, z = kw["I_y"], kw["I_z"]
            for s in np.asarray(find_equilibria(HeliParams(I_x=IX, **kw), n_starts=n_starts).stable()):
                if _between_curves(curves, y, z):
                    e1 += 1
                else:
                    far.append(float(np.max(np.abs(s[3:]))))
            i, j = int(np.argmin(np.abs(iy - y))), int(np.argmin(np.abs(iz - z)))
            regimes.append(Regime(int(reg[i, j])).name.lower() if reg[i, j] >= 0 else "not computed")
        counts = {r: regimes.count(r) for r in sorted(set(regimes))}
        text = (f"E1 is stable at {e1} of {len(vals)} points along the line ({line} = {vals[0]:.2f}..{vals[-1]:.2f}): "
                "the line runs outside the region between the fold curves")
        if far:
            rng = f"{min(far):.1f}" if round(min(far), 1) == round(max(far), 1) else f"{min(far):.1f}-{max(far):.1f}"
            text += f"; {len(far)} other stable equilibria, all with a flapping angle of {rng} rad (not the hover)"
        text += ". Map at the nearest cells: " + ", ".join(f"{k} {v}" for k, v in counts.items())
        rows.append(row_cls(claim, "L1 < 0: sink", text,
                            f"find_equilibria, {n_starts} Newton starts per point; the fold curves above",
                            "agrees" if e1 else "differs",
                            "" if e1 else "no fold or Hopf curve is crossed: the hover equilibrium E1 does not "
                            "exist on this line (it exists only for I_y > I_x, between the fold curves), so its "
                            "L1 < 0 is not a stable hover"))
    return rows


def _far_text(cells, curves) -> str:
    """Where the sink region's far border cells are: at the curves' open ends, or along them."""
    ends = [np.asarray(c.points if not isinstance(c, dict) else c["points"])[-1] for c in curves
            if (c.end if not isinstance(c, dict) else c["end"]) == "state bound"]
    tip = [c for c in cells if ends and min(np.hypot(c[0] - e[0], c[1] - e[1]) for e in ends) < 0.03]
    rest = [c for c in cells if c not in tip]
    parts = []
    if tip:
        parts.append(f"{len(tip)} near the tip (I_y < {max(c[0] for c in tip) + 0.005:.3f}), where the curves stop "
                     "because |E1| passes 1000 rad/s")
    if rest:
        parts.append(f"{len(rest)} along the curves at {min(c[3] for c in rest):.2f} to {max(c[3] for c in rest):.2f} "
                     "cells")
    return "; the others: " + ", ".join(parts)


def _speck_states(iy, iz, reg, final_state, agr) -> dict | None:
    """What the map's sink specks converged to: residual, flapping angles and rates of their final states."""
    import jax.numpy as jnp

    cells = [(int(np.argmin(np.abs(iy - y))), int(np.argmin(np.abs(iz - z)))) for y, z in agr["speck_cells"]]
    cells = [(i, j) for i, j in cells if reg[i, j] == int(Regime.SINK)]
    if not cells:
        return None
    fs = np.asarray([final_state[i, j] for i, j in cells])
    res = [float(jnp.max(jnp.abs(vector_field(0.0, jnp.asarray(y), HeliParams(I_x=IX, I_y=float(iy[i]),
                                                                               I_z=float(iz[j]))))))
           for y, (i, j) in zip(fs, cells)]
    ab = np.max(np.abs(fs[:, 3:5]), axis=1)
    return {"n_sink": len(cells), "max_f": max(res), "min_ab": float(ab.min()), "max_ab": float(ab.max()),
            "max_w": float(np.max(np.abs(fs[:, :3])))}


def _curve_values(curves: list, y: float) -> list[float]:
    """I_z of each curve at I_y = y (interpolated), ascending; the curves not reaching y are skipped."""
    zs = []
    for c in curves:
        p = np.asarray(c.points if not isinstance(c, dict) else c["points"])
        if len(p) > 1 and p[:, 0].min() <= y <= p[:, 0].max():
            o = np.argsort(p[:, 0])
            zs.append(float(np.interp(y, p[o, 0], p[o, 1])))
    return sorted(set(round(v, 12) for v in zs))


def _between_curves(curves: list, y: float, z: float) -> bool:
    """Whether (y, z) lies between the lower and the upper fold curve at I_y = y (False outside their I_y range)."""
    zs = _curve_values(curves, y)
    return len(zs) >= 2 and zs[0] < z < zs[-1]


# ---------------------------------------------------------------------------
# Cycles (issue 22): the curves of cycle bifurcations over the map, and the Fig. 6a line
# ---------------------------------------------------------------------------

#: A slow attracting cycle of the map's small-I_y corner (tests/test_cycles.py), whose branch down in I_z has
#: the Neimark-Sacker point and the fold of cycles that are continued in I_y.
CYCLE_SEED = (0.10, 0.20)
#: The Fig. 6a line (I_y = 0.233) at its first periodic point inside the printed window, from the origin.
LINE = (0.233, 0.232)
CYCLE_BOX = ((0.01, 0.35), (0.01, 0.40))
#: Per report mode: RK4 steps per period, the largest I_y step along a curve, the largest I_z step along a branch,
#: the largest arclength step of a curve (in the scaled unknowns, states included) and its most steps.
CYCLE_MODES = {"smoke": (64, 0.05, 1e-2, 2.0, 60), "quick": (128, 1e-2, 2e-3, 2.0, 200),
               "full": (256, 2e-3, 1e-3, 0.5, 800)}


def _settle(p, y0, t_end: float, dt: float = 2e-3) -> np.ndarray:
    """The state after ``t_end`` s of plain RK4 steps (the map's step) from ``y0``."""
    import jax
    import jax.numpy as jnp

    from .._bifurcation.continuation import _as_arrays
    from .._tangent import rk4_step

    n = int(round(t_end / dt))
    a = _as_arrays(p)
    return np.asarray(jax.jit(lambda y: jax.lax.fori_loop(0, n, lambda i, y: rk4_step(vector_field, 0.0, y, a, dt),
                                                          y))(jnp.asarray(y0, float)))


def cycle_curves(mode: str = "quick") -> dict[str, Any]:
    """The Neimark-Sacker and fold-of-cycles curves of the seed cycle in (I_y, I_z), and the Fig. 6a line's cycle.

    The seed cycle (after 1000 s from the origin at ``CYCLE_SEED``) is continued down in I_z; its first NS
    point and fold of cycles are continued in I_y both ways (``continue_cycle_curve``). The line's cycle
    (1000 s from the origin at ``LINE``) is continued both ways in I_z, and the branch is switched at its
    first period doubling above (the doubled cycle, followed until it closes or leaves the span).
    """
    import time

    from .._bifurcation.cycle_branches import continue_cycle
    from .._bifurcation.cycle_curves import continue_cycle_curve
    from .._bifurcation.shooting import Shooting, find_cycle

    steps, dy, dz, ds_max, n_max = CYCLE_MODES[mode]
    spec = Shooting(steps=steps)
    t0 = time.perf_counter()
    p = HeliParams(I_x=IX, I_y=CYCLE_SEED[0], I_z=CYCLE_SEED[1])
    c = find_cycle(vector_field, _settle(p, np.zeros(5), 1000.0), p, spec=spec)
    down = continue_cycle(vector_field, c, p, "I_z", (CYCLE_SEED[1], 0.06), spec=spec, dp_max=dz, ds_max=1.0,
                          max_steps=400)
    first = {}
    for e in down.events:
        if e.refined and e.kind in ("neimark_sacker", "fold") and e.kind not in first:
            first[e.kind] = e
    curves = []
    for kind, e in first.items():
        pe = p.replace(I_z=float(e.parameter))
        for end in CYCLE_BOX[0]:
            curves.append(continue_cycle_curve(vector_field, e, pe, ("I_y", "I_z"), (CYCLE_SEED[0], end), spec=spec,
                                               dp_max=dy, ds_max=ds_max, max_steps=n_max, box=CYCLE_BOX))
    t_curves = time.perf_counter() - t0
    pl = HeliParams(I_x=IX, I_y=LINE[0], I_z=LINE[1])
    cl = find_cycle(vector_field, _settle(pl, np.zeros(5), 1000.0), pl, spec=spec)
    line = [continue_cycle(vector_field, cl, pl, "I_z", (LINE[1], end), spec=spec, dp_max=dz / 2, ds_max=1.0,
                           max_steps=400) for end in (IZ_WINDOW_SPAN[1], IZ_WINDOW_SPAN[0])]
    pd = [e for e in line[0].events if e.kind == "period_doubling" and e.refined][:1]
    doubled = (continue_cycle(vector_field, pd[0], pl, "I_z", IZ_WINDOW_SPAN, spec=Shooting(steps=2 * steps),
                              dp_max=dz / 4, ds_max=1.0, max_steps=600) if pd else None)
    return {"seed_cycle": c, "seed_branch": down, "curves": curves, "line_cycle": cl, "line": line,
            "doubled": doubled, "settings": f"shooting, {steps} RK4 steps per period; curves: continue_cycle_curve, "
            f"I_y steps <= {dy:g}; branches: I_z steps <= {dz:g}", "wall_s": {"curves": t_curves,
                                                                             "line": time.perf_counter() - t0 - t_curves}}


#: The I_z span of the Fig. 6a line's cycle branches.
IZ_WINDOW_SPAN = (0.20, 0.26)


def _stable_runs(b) -> list[tuple[float, float]]:
    st, p = np.asarray(b.stable), np.asarray(b.params)
    runs, k = [], 0
    while k < len(st):
        if st[k]:
            j = k
            while j + 1 < len(st) and st[j + 1]:
                j += 1
            runs.append((float(min(p[k], p[j])), float(max(p[k], p[j]))))
            k = j + 1
        else:
            k += 1
    return runs


def cycle_rows(iy, iz, reg, cc: dict[str, Any], row_cls, map_label: str) -> list:
    """Report rows: which region each cycle curve bounds and how well; what the Fig. 6a line's cycle does."""
    from .._paper import IZ_CHAOS

    rows = []
    valid = reg >= 0
    by_kind: dict[str, list] = {}
    for c in cc["curves"]:
        by_kind.setdefault(c.kind, []).append(c)
    for kind, cs in by_kind.items():
        lo = min(float(np.min(np.asarray(c.points)[:, 0])) for c in cs)
        hi = max(float(np.max(np.asarray(c.points)[:, 0])) for c in cs)
        in_range = ((iy >= lo) & (iy <= hi))[:, None] & np.ones(len(iz), bool)[None]
        below = np.zeros(reg.shape, bool)
        if kind == "cycle_fold":
            region = valid & (reg != int(Regime.UNBOUNDED))
            below[:, 1:] = reg[:, :-1] == int(Regime.UNBOUNDED)
            what, paper = "the lower border of the bounded wedge (cells above unbounded ones)", \
                "the wedge's lower edge over the unbounded (purple) region (no mechanism named)"
        else:
            region = valid & (reg == int(Regime.PERIODIC))
            below[:, 1:] = (reg[:, :-1] != int(Regime.PERIODIC)) & valid[:, :-1]
            what, paper = "the lower border of the periodic region", "periodic (yellow) region (no mechanism named)"
        agr = region_border(iy, iz, region, valid, cs, near=in_range & below)
        pts = np.concatenate([np.asarray(c.points) for c in cs])
        cond = max(float(np.max(c.condition)) for c in cs)
        extra = ""
        if kind == "neimark_sacker":
            ang = np.concatenate([np.asarray(c.angles) for c in cs])
            extra = (f", angle {ang.min():.3f}..{ang.max():.3f} rad (a torus is born below it: the slow cycle is "
                     "unstable through a complex pair there)")
        per = np.concatenate([np.asarray(c.periods) for c in cs])
        ends = ", ".join(sorted({c.end for c in cs}))
        rows.append(row_cls(
            f"Fig. 6c: the {kind.replace('_', ' ')} curve of the slow cycles (I_x = {IX})", paper,
            f"{len(pts)} points, I_y {lo:.3f}..{hi:.3f}, I_z {pts[:, 1].min():.4f}..{pts[:, 1].max():.4f}, period "
            f"{per.min():.3f}..{per.max():.3f} s{extra}; ends: {ends}; max | |mu| - 1 | or |mu -+ 1| along it "
            f"{cond:.1e}. {agr['within']} of {agr['n_border']} cells of {what} over its I_y range lie within one "
            f"grid cell ({100 * agr['fraction']:.1f} %, 95 % interval {100 * agr['wilson95'][0]:.1f}-"
            f"{100 * agr['wilson95'][1]:.1f} %)",
            cc["settings"] + f"; {map_label}", "agrees" if agr["fraction"] >= 0.9 else "differs",
            "" if agr["fraction"] >= 0.9 else f"the map's border lies farther than one cell from the curve at "
            f"{agr['n_border'] - agr['within']} cells: the regime from the origin changes away from the bifurcation "
            "(a slowly attracting or coexisting attractor)"))
    # The Fig. 6a line.
    up, dn = cc["line"]
    runs = sorted(_stable_runs(up) + _stable_runs(dn))
    stable = (min(r[0] for r in runs), max(r[1] for r in runs)) if runs else None
    evs = sorted([e for b in (up, dn) for e in b.events if e.refined], key=lambda e: e.parameter)
    ev_txt = ", ".join(f"{e.kind.replace('_', ' ')} at {e.parameter:.5f}" for e in evs)
    w0, w1 = IZ_CHAOS
    cover = 0.0 if stable is None else max(0.0, min(stable[1], w1) - max(stable[0], w0)) / (w1 - w0)
    pds = [e for e in up.events if e.kind == "period_doubling" and e.refined][:1]
    d = cc["doubled"]
    route = "no period doubling above the start"
    sub = None
    if pds and d is not None:
        dp, dst = np.asarray(d.params), np.asarray(d.stable)
        below = float(np.median(dp)) < pds[0].parameter
        # Subcritical: the attracting cycle meets, at its period doubling, a doubled cycle that exists on its
        # stable side and is unstable there (no attracting doubled cycle takes over: no cascade starts).
        sub = below and not dst[:5].any()
        runs = _stable_runs(d)
        route = (f"the period doubling at {pds[0].parameter:.5f} is "
                 + ("subcritical (the doubled cycle exists below it and is unstable near it)" if sub else
                    "supercritical (the doubled cycle exists above it)" if not below else
                    "followed by an attracting doubled cycle below it")
                 + f"; the doubled branch spans I_z {dp.min():.5f}..{dp.max():.5f} and ends {d.end!r}"
                 + (f", attracting only on {', '.join(f'{a:.5f}..{b:.5f}' for a, b in runs)}" if runs else
                    ", nowhere attracting"))
    ns = [e for e in evs if e.kind == "neimark_sacker" and w0 <= e.parameter <= w1]
    i = int(np.argmin(np.abs(iy - LINE[0])))
    inwin = (iz >= w0) & (iz <= w1)
    labels = [Regime(int(r)).name.lower() if r >= 0 else "not computed" for r in reg[i, inwin]]
    counts = ", ".join(f"{k} {labels.count(k)}" for k in sorted(set(labels))) or "no cell in the window"
    verdict = "neither a cascade nor a torus breakdown of this cycle" if (sub and not ns) else "see the events"
    both = 0 if stable is None else int(np.sum((reg[i] == int(Regime.CHAOTIC)) & (iz >= stable[0]) & (iz <= stable[1])))
    rows.append(row_cls(
        f"Fig. 6a line (I_y = {LINE[0]}): what the cycle does as I_z enters the chaotic window [{w0}, {w1}]",
        "chaotic window (route to chaos not named)",
        f"the attracting cycle from the origin at I_z = {LINE[1]} (T = {float(cc['line_cycle'].period):.4f} s) is "
        f"attracting on I_z {stable[0]:.5f}..{stable[1]:.5f} ({100 * cover:.0f} % of the window); events: {ev_txt}; "
        f"{route}; {'a Neimark-Sacker point in the window' if ns else 'no Neimark-Sacker point'}: {verdict}. "
        f"The map's column I_y = {iy[i]:.4f} in the window: {counts}" if stable else "no attracting cycle found",
        cc["settings"], "unresolved",
        "the cycle is lost by a subcritical period doubling and a fold of cycles (a hard loss, no cascade)"
        + (f"; {both} chaotic cells of the map's column lie inside its attracting range, so there the chaos from the "
           "origin coexists with it (another attractor)" if both else "")
        + "; how the chaotic attractor is born (a crisis?) is not decided here" if sub else
        "the route is not decided by this cycle's branch"))
    return rows


def region_border(iy: np.ndarray, iz: np.ndarray, region: np.ndarray, valid: np.ndarray, curves: list,
                  near: np.ndarray | None = None) -> dict[str, Any]:
    """The border cells of a region of a 2-D map within one grid cell of the curves, with a Wilson interval.

    A border cell is a valid cell of the region with a valid 4-neighbour outside it; ``near`` (a mask)
    restricts the count to the part of the border a curve could bound. Distances are in grid steps per
    axis to the curves' polylines (as :func:`border_agreement` measures E1's fold curves).
    """
    from .._analysis.stats import wilson

    region, valid = np.asarray(region, bool), np.asarray(valid, bool)
    border = np.zeros(region.shape, bool)
    for ax in (0, 1):
        for sh in (1, -1):
            edge = np.zeros(region.shape, bool)
            idx = [slice(None)] * 2
            idx[ax] = 0 if sh == 1 else -1
            edge[tuple(idx)] = True
            border |= region & valid & np.roll(valid, sh, axis=ax) & ~edge & ~np.roll(region, sh, axis=ax)
    if near is not None:
        border &= np.asarray(near, bool)
    dy, dz = float(np.mean(np.diff(iy))), float(np.mean(np.diff(iz)))
    I, J = np.nonzero(border)
    P = np.stack([iy[I] / dy, iz[J] / dz], 1)
    segs = [np.asarray(c["points"] if isinstance(c, dict) else c.points) / [dy, dz] for c in curves]
    A = np.concatenate([q[:-1] for q in segs if len(q) > 1])
    B = np.concatenate([q[1:] for q in segs if len(q) > 1])
    dist = (np.concatenate([_point_segment_distance(P[k:k + 512], A, B) for k in range(0, len(P), 512)])
            if len(P) else np.zeros(0))
    within = int(np.sum(dist <= 1.0))
    lo, hi = wilson(within, len(P)) if len(P) else (0.0, 1.0)
    return {"n_border": int(len(P)), "within": within, "fraction": within / len(P) if len(P) else float("nan"),
            "wilson95": [float(lo), float(hi)], "cells": (I, J), "distance": dist}
