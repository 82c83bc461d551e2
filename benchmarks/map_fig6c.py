"""End to end: the Fig. 6c (I_y, I_z) map at paper resolution, and its agreement with brute force.

Runs ``sweeps/fig6c_inertia_map.py`` (the reproduction settings: dt = 2e-3,
500 s transient, 500 s measured, k = 3) with helijax's defaults (native
backend, early exits) into an HDF5 file, then recomputes a random subsample
of its points by brute force (every point run for the full time, no early
exit) and compares the regime labels point by point.

    python benchmarks/map_fig6c.py [--resolution 200] [--sample 400] [--out fig6c_200.h5] [--json out.json]

The sweep is resumable (``--resume``): a killed run continues where it stopped
(its wall time is then the sum over the runs, as the file records).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

import helijax as hj
from helijax._engine import resolve_backend
from helijax._regimes import Regime
from helijax._scripts import load_sweep_script
from helijax._sweep import TileRunner
from _common import cpu_model, finish

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=200)
    ap.add_argument("--sample", type=int, default=400, help="points recomputed by brute force")
    ap.add_argument("--out", default="fig6c_map.h5")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    build = load_sweep_script(os.path.join(HERE, "..", "sweeps", "fig6c_inertia_map.py"))
    spec = build(a.resolution)
    if a.sample < 1 or a.sample > spec.n_points:
        raise SystemExit(f"--sample must be in 1..{spec.n_points}")
    if os.path.exists(a.out) and not a.resume:
        raise SystemExit(f"{a.out} exists: pass --resume or remove it")
    summary = hj.run_sweep(spec, a.out, resume=a.resume, progress=sys.stderr.isatty())
    ds = hj.load(a.out)
    wall = float(ds.attrs["wall_time_s"])
    regime = ds.regime.values.ravel()
    ext = ds.exit.values.ravel()

    rng = np.random.default_rng(a.seed)
    flat = np.sort(rng.choice(spec.n_points, size=a.sample, replace=False))
    brute = TileRunner(dataclasses.replace(spec, early_exit=False))
    t = time.perf_counter()
    ref = {k: [] for k in ("regime", "lyapunov", "exit")}
    for i in range(0, len(flat), brute.tile_size):
        out = brute(flat[i:i + brute.tile_size])
        for k in ref:
            ref[k].append(out[k])
    brute_wall = time.perf_counter() - t
    ref = {k: np.concatenate(v) for k, v in ref.items()}
    same = regime[flat] == ref["regime"]
    l1 = ds.lyapunov.values.reshape(spec.n_points, -1)[flat, 0]
    full_run = ext[flat] == 0
    # Points that ran in full in the sweep must match brute force bit for bit.
    bitwise = bool(np.array_equal(l1[full_run], ref["lyapunov"][full_run, 0], equal_nan=True))
    names = [r.name.lower() for r in Regime]
    disagree = [{"I_y": float(spec.axes[0].values[i // spec.shape[1]]), "I_z": float(spec.axes[1].values[i % spec.shape[1]]),
                 "sweep": names[regime[i]], "brute": names[ref["regime"][j]], "exit": int(ext[i]),
                 "L1_sweep": float(l1[j]), "L1_brute": float(ref["lyapunov"][j, 0])}
                for j, i in enumerate(flat) if not same[j]]
    per_point_brute = brute_wall / a.sample
    counts = {n: int(np.sum(regime == r)) for n, r in zip(names, Regime)}
    exits = {"full_run": int(np.sum(ext == 0)), "equilibrium": int(np.sum(ext == 1)),
             "unbounded_early": int(np.sum(ext == 2))}
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; backend {resolve_backend(spec.backend)}")
    print(f"Fig. 6c map {spec.shape[0]}x{spec.shape[1]} = {spec.n_points} points, dt={spec.dt}, "
          f"t_transient={spec.t_transient}, t_measure={spec.t_measure}, k={spec.k}")
    print(f"  wall time {wall:.0f} s ({wall / 60:.1f} min), {wall / spec.n_points * 1e3:.1f} ms/point")
    print(f"  brute force (no early exit): {per_point_brute * 1e3:.1f} ms/point "
          f"-> {per_point_brute * spec.n_points / 60:.1f} min for the whole map")
    print(f"  regimes: {counts}")
    print(f"  exits: {exits}")
    print(f"  agreement with brute force on {a.sample} random points: {same.mean() * 100:.2f} % "
          f"({len(disagree)} differ); full-run points bitwise equal: {bitwise}")
    for d in disagree[:20]:
        print(f"    differs: {d}")
    return finish({"resolution": a.resolution, "points": spec.n_points, "wall_s": wall,
                   "brute_s_per_point": per_point_brute, "brute_estimate_s": per_point_brute * spec.n_points,
                   "sample": a.sample, "agreement": float(same.mean()), "full_run_bitwise": bitwise,
                   "disagreements": disagree, "regimes": counts, "exits": exits,
                   "sweep_summary": {k: v for k, v in summary.items() if k != "path"}}, a.json)


if __name__ == "__main__":
    main()
