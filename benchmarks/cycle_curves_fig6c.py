"""Curves of cycle bifurcations in (I_y, I_z) at I_x = 0.29 over the Fig. 6c map: Neimark-Sacker, fold of cycles and
period doubling, each traced by true two-parameter continuation (``hj.continue_cycle_curve``).

    python benchmarks/cycle_curves_fig6c.py --map MAP.h5 --floquet FQ.h5 [--seed-iy 0.10]
        [--curves benchmarks/results_cycle_curves_fig6c.h5] [--png docs/fig6c_cycle_curves.png]
        [--json benchmarks/results_cycle_curves_fig6c.json]

1. The seed column I_y = ``--seed-iy``: its attracting cycle with the smallest I_z (from
   ``benchmarks/floquet_fig6c.py --floquet-out FQ.h5``) is found again with ``find_cycle`` and continued
   down in I_z (``continue_cycle``); its first Neimark-Sacker point and first fold of cycles are continued
   in (I_y, I_z) both ways (``continue_cycle_curve``).
2. The Fig. 6a line's cycle (I_y = 0.233, I_z = 0.22, reached from the map's orbit at I_z = 0.232) is
   continued both ways in I_z; its period doublings are continued in (I_y, I_z).
3. Checks independent of the curves: at other I_y, ``continue_cycle`` alone locates the NS / fold points
   (``--check-iy``); the curves must pass through them.

The border share: for each curve, the map's border cells of the region it is compared with that lie
within one grid cell of it (as the report does for E1's fold curves), over the curve's I_y range:
* fold of cycles: the lower border of the cycles' wedge (cells not ``unbounded`` whose lower
  I_z neighbour is ``unbounded``);
* Neimark-Sacker: the lower border of the re-decided ``periodic`` region (periodic cells whose lower
  neighbour is not periodic);
* period doubling: every border cell of the re-decided ``periodic`` region (a PD of the attracting cycle
  ends the periodic regime from the origin only where the doubled cycle is not attracting).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import xarray as xr

import helijax as hj
from helijax._bifurcation.continuation import save_curves
from helijax._bifurcation.cycle_curves import continue_cycle_curve, cycle_curve_points
from helijax._paper import FIG6_IX
from helijax._report.bifurcation import region_border
from _common import cpu_model, finish

R = hj.Regime
BOX = ((0.01, 0.35), (0.01, 0.40))
SPEC = hj.Shooting(steps=256)
CURVE_KW = dict(dp_max=2e-3, ds_max=0.5, max_steps=800, box=BOX, spec=SPEC)


def column_cycle(iy_val, iy, iz, fs, fq):
    """The attracting cycle with the smallest I_z of the map column nearest iy_val, found again by find_cycle."""
    i = int(np.argmin(np.abs(iy - iy_val)))
    col = fq["floquet_verdict"].values[i] == 1
    j = int(np.flatnonzero(col)[0])
    p = hj.HeliParams(I_x=FIG6_IX, I_y=float(iy[i]), I_z=float(iz[j]))
    c = hj.find_cycle(hj.vector_field, fs[i, j], p, period_guess=float(fq["floquet_period"].values[i, j]), spec=SPEC)
    return p, c


def down_events(p, c, low):
    b = hj.continue_cycle(hj.vector_field, c, p, "I_z", (float(p.I_z), low), spec=SPEC, dp_max=1e-3, ds_max=1.0,
                          max_steps=250)
    out = {}
    for e in b.events:
        if e.refined and e.kind not in out:
            out[e.kind] = e
    return b, out


def trace(e, p, label):
    """The event's curve in (I_y, I_z), both ways in I_y from its column."""
    pe = p.replace(I_z=float(e.parameter))
    parts = []
    for end in BOX[0]:
        t = time.perf_counter()
        c = continue_cycle_curve(hj.vector_field, e, pe, ("I_y", "I_z"), (float(p.I_y), end), **CURVE_KW)
        w = time.perf_counter() - t
        P = np.asarray(c.points)
        print(f"  {label} -> I_y {end}: {len(c)} points, ({P[0, 0]:.4f}, {P[0, 1]:.4f}) .. ({P[-1, 0]:.4f}, "
              f"{P[-1, 1]:.4f}), end {c.end}, T {np.min(c.periods):.4f}..{np.max(c.periods):.4f}, max condition "
              f"{np.max(c.condition):.1e}, {w:.0f} s", flush=True)
        parts.append((c, w))
    return parts


def join(parts):
    """One curve from the two halves (the second reversed, the shared first point once)."""
    (a, _), (b, _) = parts
    cat = lambda x, y: np.concatenate([np.asarray(y)[::-1], np.asarray(x)[1:]])  # noqa: E731
    return hj.CycleCurve(a.kind, a.parameters, cat(a.points, b.points), cat(a.states, b.states),
                         cat(a.periods, b.periods), cat(a.angles, b.angles), cat(a.multipliers, b.multipliers),
                         cat(a.residual, b.residual), f"{b.end} / {a.end}", a.steps, a.segments)


def border_share(c, iy, iz, reg, valid):
    lo, hi = float(np.min(c.points[:, 0])), float(np.max(c.points[:, 0]))
    in_range = ((iy >= lo) & (iy <= hi))[:, None] & np.ones(len(iz), bool)[None]
    if c.kind == "cycle_fold":
        region = valid & (reg != R.UNBOUNDED)
        below = np.zeros_like(region)
        below[:, 1:] = reg[:, :-1] == R.UNBOUNDED
        near, what = in_range & below, "the lower border of the cycles' wedge (not unbounded above unbounded)"
    elif c.kind == "neimark_sacker":
        region = valid & (reg == R.PERIODIC)
        below = np.zeros_like(region)
        below[:, 1:] = (reg[:, :-1] != R.PERIODIC) & valid[:, :-1]
        near, what = in_range & below, "the lower border of the re-decided periodic region"
    else:
        region = valid & (reg == R.PERIODIC)
        near, what = in_range, "the border of the re-decided periodic region"
    agr = region_border(iy, iz, region, valid, [c], near=near)
    d = agr["distance"]
    return {"region": what, "n_border": agr["n_border"], "within": agr["within"], "fraction": agr["fraction"],
            "wilson95": agr["wilson95"], "median_distance_cells": float(np.median(d)) if len(d) else None,
            "I_y_range": [lo, hi]}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", required=True)
    ap.add_argument("--floquet", required=True, help="the Floquet Dataset of the map (floquet_fig6c.py --floquet-out)")
    ap.add_argument("--seed-iy", type=float, default=0.10)
    ap.add_argument("--check-iy", type=float, nargs="*", default=(0.06, 0.14))
    ap.add_argument("--no-pd", action="store_true", help="skip the Fig. 6a line's period doublings")
    ap.add_argument("--curves", default="results_cycle_curves_fig6c.h5")
    ap.add_argument("--png", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs",
                                                  "fig6c_cycle_curves.png"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, load {os.getloadavg()}")
    d = hj.load(a.map)
    fq = xr.open_dataset(a.floquet, engine="h5netcdf").load().transpose("I_y", "I_z")
    iy, iz = d.I_y.values, d.I_z.values
    fs = d.final_state.transpose("I_y", "I_z", "state").values
    t0 = time.perf_counter()
    out: dict = {"seed": {}, "curves": {}, "checks": []}

    # 1. The seed column's NS and fold of cycles.
    p, c = column_cycle(a.seed_iy, iy, iz, fs, fq)
    t = time.perf_counter()
    b, evs = down_events(p, c, max(0.011, float(p.I_y) - 0.04))
    print(f"1. seed I_y = {float(p.I_y):.4f}, cycle at I_z = {float(p.I_z):.4f} (T {float(c.period):.4f}); down in "
          f"I_z: " + ", ".join(f"{k} at {e.parameter:.5f}" for k, e in evs.items())
          + f" ({time.perf_counter() - t:.0f} s)", flush=True)
    out["seed"] = {"I_y": float(p.I_y), "I_z": float(p.I_z), "period": float(c.period),
                   "events": {k: e.describe() for k, e in evs.items()}}
    curves, walls = [], {}
    for kind in ("neimark_sacker", "fold"):
        if kind in evs:
            parts = trace(evs[kind], p, kind)
            curves.append(join(parts))
            walls[curves[-1].kind] = sum(w for _, w in parts)

    # 2. The Fig. 6a line's period doublings.
    if not a.no_pd:
        from helijax._report.bifurcation import LINE, _settle

        # The line's attracting cycle after 1000 s from the origin at its first periodic point in the window
        # (as the report's rows), continued both ways in I_z.
        pl = hj.HeliParams(I_x=FIG6_IX, I_y=LINE[0], I_z=LINE[1])
        cl = hj.find_cycle(hj.vector_field, _settle(pl, np.zeros(5), 1000.0), pl, spec=SPEC)
        pds = []
        for span in ((LINE[1], 0.26), (LINE[1], 0.20)):
            bl = hj.continue_cycle(hj.vector_field, cl, pl, "I_z", span, spec=SPEC, dp_max=5e-4, ds_max=1.0,
                                   max_steps=400)
            pds += [e for e in bl.events if e.kind == "period_doubling" and e.refined][:1]
        print(f"2. Fig. 6a line I_y = {float(pl.I_y):.4f}: cycle T {float(cl.period):.4f} at I_z = {LINE[1]}; period "
              f"doublings at I_z = {[round(e.parameter, 5) for e in pds]}", flush=True)
        out["line_pd"] = [e.describe() for e in pds]
        for k, e in enumerate(pds):
            parts = trace(e, pl.replace(I_z=float(e.parameter)), f"period_doubling {k}")
            curves.append(join(parts))
            walls[f"period_doubling_{k}"] = sum(w for _, w in parts)
    t_curves = time.perf_counter() - t0

    # 3. Independent one-parameter checks at other I_y.
    for yv in a.check_iy:
        pc, cc = column_cycle(yv, iy, iz, fs, fq)
        _, ev2 = down_events(pc, cc, max(0.011, float(pc.I_y) - 0.04))
        for c_ in curves:
            key = {"neimark_sacker": "neimark_sacker", "cycle_fold": "fold"}.get(c_.kind)
            if key in ev2:
                on = cycle_curve_points(c_, float(pc.I_y))
                dz = float(np.min(np.abs(on - ev2[key].parameter))) if len(on) else float("nan")
                out["checks"].append({"I_y": float(pc.I_y), "kind": c_.kind, "one_parameter": ev2[key].parameter,
                                      "curve": on.tolist(), "difference": dz})
                print(f"3. check I_y = {float(pc.I_y):.4f}: continue_cycle's {key} at I_z = {ev2[key].parameter:.6f}; "
                      f"the curve there {on.round(6).tolist()}: difference {dz:.2e}", flush=True)

    save_curves(a.curves, curves, {"I_x": FIG6_IX, "method": "continue_cycle_curve (extended shooting systems)"})
    reg = fq["regime"].values
    valid = reg >= 0
    res = {}
    for k, c_ in enumerate(curves):
        key = c_.kind if c_.kind != "period_doubling" else f"period_doubling_{sum(x.kind == c_.kind for x in curves[:k])}"
        res[key] = border_share(c_, iy, iz, reg, valid)
        r = res[key]
        out["curves"][key] = {**c_.describe(), "wall_s": walls.get(key), "angle_range": [float(np.min(c_.angles)),
                                                                                         float(np.max(c_.angles))]}
        print(f"  {key} curve ({len(c_)} points, I_y {r['I_y_range'][0]:.3f}..{r['I_y_range'][1]:.3f}) vs {r['region']}: "
              f"{r['within']} of {r['n_border']} border cells within one cell ({100 * r['fraction']:.1f} % "
              f"[{100 * r['wilson95'][0]:.1f}, {100 * r['wilson95'][1]:.1f}]); median distance "
              f"{r['median_distance_cells']} cells")
    png = draw(d, fq, curves, a.png)
    print(f"  curves {a.curves}, figure {png}; {t_curves:.0f} s for the curves")
    return finish({"benchmark": "cycle_curves_fig6c", "map": os.path.abspath(a.map), **out, "border": res,
                   "wall_s": t_curves, "curve_wall_s": walls, "curves_file": a.curves, "png": png,
                   "load_average": os.getloadavg()}, a.json)


def draw(d, fq, curves, path):
    import matplotlib.pyplot as plt

    from helijax.plot import draw_curves, regime_map

    d2 = d.copy()
    d2["regime"] = (d.regime.dims, fq["regime"].transpose(*d.regime.dims).values.astype(np.int8), d.regime.attrs)
    fig = regime_map(d2)
    ax = fig.axes[0]
    draw_curves(ax, curves, "I_y", "I_z")
    ax.set_xlim(0.01, 0.35)
    ax.set_ylim(0.01, 0.40)
    ax.set_title(f"Fig. 6c ({d.sizes['I_y']} x {d.sizes['I_z']}) re-decided by the Floquet multipliers, "
                 f"I_x = {FIG6_IX}\nwith the curves of cycle bifurcations (two-parameter continuation)")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return os.path.abspath(path)


if __name__ == "__main__":
    main()
