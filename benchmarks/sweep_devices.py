"""Sweep throughput on 1 device vs all local devices, side by side in one process.

helijax exposes every CPU core as a JAX device and shards each tile over
them (shard_map). This measures the tile runner on the same tiles with one
device and with all of them, after compilation, and prints the ratio.

    python benchmarks/sweep_devices.py [--points 1024] [--t-measure 10] [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import helijax as hj
from helijax._sweep import TileRunner
from _common import cpu_model, finish


def measure(runner: TileRunner, tiles: list[np.ndarray], repeats: int) -> tuple[float, float]:
    t = time.perf_counter()
    runner(tiles[0])  # compile
    compile_s = time.perf_counter() - t
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for flat in tiles:
            runner(flat)
        best = min(best, time.perf_counter() - t)
    return compile_s, best


def main(argv=None):
    import jax

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--t-measure", type=float, default=10.0)
    ap.add_argument("--k", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    n = int(np.sqrt(a.points))
    spec = hj.SweepSpec("bench", axes=(hj.Axis.linspace("I_y", 0.1, 0.6, n), hj.Axis.linspace("I_z", 0.1, 0.6, n)),
                        params={"I_x": 0.29}, k=a.k, t_transient=a.t_measure / 2, t_measure=a.t_measure)
    devices = jax.local_devices()
    steps = (spec.t_transient + spec.t_measure) / spec.dt
    rows = []
    for devs in ([devices[0]], devices):
        runner = TileRunner(spec, devices=devs)
        tiles = [np.arange(i, min(i + runner.tile_size, spec.n_points)) for i in range(0, spec.n_points, runner.tile_size)]
        compile_s, wall = measure(runner, tiles, a.repeats)
        rows.append({"devices": len(devs), "tile_size": runner.tile_size, "points": spec.n_points,
                     "compile_s": compile_s, "wall_s": wall, "points_per_s": spec.n_points / wall,
                     "ns_per_point_step": wall / (spec.n_points * steps) * 1e9})
    ratio = rows[1]["points_per_s"] / rows[0]["points_per_s"]
    print(f"machine: {cpu_model()}, {len(devices)} CPU devices, "
          f"k={a.k}, float64, {steps:.0f} RK4 steps per point")
    print(f"{'devices':>8} {'tile':>6} {'compile s':>10} {'wall s':>8} {'points/s':>10} {'ns/pt-step':>11}")
    for r in rows:
        print(f"{r['devices']:>8} {r['tile_size']:>6} {r['compile_s']:>10.2f} {r['wall_s']:>8.2f} "
              f"{r['points_per_s']:>10.1f} {r['ns_per_point_step']:>11.0f}")
    print(f"speed-up {len(devices)} devices / 1 device: {ratio:.2f}x")
    return finish({"rows": rows, "speedup": ratio, "k": a.k, "steps_per_point": steps}, a.json)


if __name__ == "__main__":
    main()
