"""End to end: the Fig. 6c (I_y, I_z) map at paper resolution, and its agreement with brute force.

Runs ``sweeps/fig6c_inertia_map.py`` (the reproduction settings: dt = 2e-3,
500 s transient, 500 s measured, k = 3) with helijax's defaults (native
backend, early exits) into an HDF5 file, then recomputes a random subsample
of its points by brute force (every point run for the full time, no early
exit) and compares the regime labels point by point.

    python benchmarks/map_fig6c.py [--resolution 200] [--sample 400] [--out fig6c_200.h5] [--json out.json]
    python benchmarks/map_fig6c.py --evidence-cost [--resolution 30] [--repeats 3] [--full-map fig6c_200.h5]
                                   [--json out.json]

    python benchmarks/map_fig6c.py --adaptive [--resolution 200] [--coarse 8] [--guard 0.02]
                                   [--check-sample 0] [--no-brute] [--map-out FILE] [--json out.json]
    python benchmarks/map_fig6c.py --adaptive --check FILE [--check-sample 2000] [--json out.json]

The 1000 x 1000 map (issue 27: <= 20 min on 2 cores), then its check, timed apart:

    python benchmarks/map_fig6c.py --adaptive --resolution 1000 --guard 0.01 --no-brute \
        --map-out fig6c_1000.h5 --json benchmarks/results_adaptive_fig6c_1000.json
    python benchmarks/map_fig6c.py --adaptive --check fig6c_1000.h5 --check-sample 2000 \
        --json benchmarks/results_adaptive_fig6c_1000_check.json

``--adaptive`` (issue 27) runs the same map adaptively (``hj.Refinement``, compare="regime")
and by brute force (every point), in one process, one after the other after a warm-up of
both, and compares them cell by cell: label agreement, every brute-force chaotic cell within
one cell of a computed chaotic cell (else listed as missed), points integrated and wall time.
With ``--no-brute`` (the 1000 x 1000 map) only the adaptive map runs, and ``--check-sample N``
recomputes N random cells on their own (the sweep's settings, no adaptivity) against it;
``--check FILE`` does only that, on a finished adaptive map, so that the check is timed apart.
Both print a table of the refinement's rounds (points computed, guard samples, mismatches).

``--evidence-cost`` (issue 15) instead runs the same map without and with the
regime evidence (the outputs of ``EVIDENCE_OUTPUTS``) in one process, in
``--repeats`` interleaved pairs (off-on, on-off, ...), after a warm-up of both
on a 2 x 2 map, of the analysis and a burn-in run of the whole map
(compilation, timed apart), and reports
per pair the added wall and CPU time and the evidence step's own time (timed
inside the sweep), with their median and spread; with ``--full-map`` (a
finished 200 x 200 file without the evidence) it estimates the full map's
added cost from the measured cost per evidence window (see ``evidence_cost``).

The sweep is resumable (``--resume``): a killed run continues where it stopped
(its wall time is then the sum over the runs, as the file records).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Callable

import numpy as np

import helijax as hj
from helijax._engine import resolve_backend
from helijax._analysis.regimes import Regime
from helijax._sweep.scripts import load_sweep_script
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
    ap.add_argument("--evidence-cost", action="store_true", help="the evidence's added cost, side by side")
    ap.add_argument("--full-map", default=None, help="with --evidence-cost: a 200 x 200 map to extrapolate to")
    ap.add_argument("--repeats", type=int, default=3, help="with --evidence-cost: interleaved pairs of runs")
    ap.add_argument("--analysis", choices=("auto", "xla"), default="auto",
                    help="with --evidence-cost: 'xla' forces the evidence analysis into XLA (the GPU path; "
                         "on a CPU the cost before the native analysis)")
    ap.add_argument("--windows-per-point", default=os.path.join(HERE, "results_evidence_fig6c.json"),
                    help="with --full-map: the re-measure whose evidence windows per examined point are used")
    ap.add_argument("--adaptive", action="store_true", help="adaptive against brute force, side by side")
    ap.add_argument("--coarse", type=int, default=8, help="with --adaptive: the coarse grid's step")
    ap.add_argument("--guard", type=float, default=0.02, help="with --adaptive: the guard share")
    ap.add_argument("--no-brute", action="store_true", help="with --adaptive: skip the brute-force map")
    ap.add_argument("--check-sample", type=int, default=0, help="with --adaptive: cells recomputed on their own")
    ap.add_argument("--map-out", default=None, help="with --adaptive: keep the adaptive map in this file")
    ap.add_argument("--check", default=None, help="with --adaptive: only check this finished adaptive map")
    a = ap.parse_args(argv)
    build = load_sweep_script(os.path.join(HERE, "..", "sweeps", "fig6c_inertia_map.py"))
    if a.adaptive:
        from _adaptive_bench import adaptive_compare

        return adaptive_compare(build, a)
    if a.evidence_cost:
        return evidence_cost(build, a)
    spec = build(a.resolution)
    if a.sample < 1 or a.sample > spec.n_points:
        raise SystemExit(f"--sample must be in 1..{spec.n_points}")
    if os.path.exists(a.out) and not a.resume:
        raise SystemExit(f"{a.out} exists: pass --resume or remove it")
    levels, undo = time_levels()
    summary = hj.run_sweep(spec, a.out, resume=a.resume, progress=sys.stderr.isatty())
    undo()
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
    for lv, row in sorted(levels.items()):
        print(f"  refinement level {lv} (dt = {spec.benettin(lv).dt:g}): {row['lanes']} lanes, "
              f"{row['wall_s']:.0f} s ({row['wall_s'] / max(wall, 1e-9) * 100:.0f} % of the sweep's wall time)")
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
                   "levels": {str(lv): row for lv, row in sorted(levels.items())},
                   "sweep_summary": {k: v for k, v in summary.items() if k != "path"}}, a.json)


def time_levels() -> tuple[dict, Callable[[], None]]:
    """Wraps ``TileRunner._run`` to sum, per refinement level, the lanes run and the wall time (this process).

    Returns (the sums by level, a function that removes the wrapper).
    """
    levels: dict = {}
    inner = TileRunner._run

    def timed_run(self, flat, level=0):
        t = time.perf_counter()
        try:
            return inner(self, flat, level)
        finally:
            row = levels.setdefault(level, {"lanes": 0, "wall_s": 0.0})
            row["lanes"] += len(flat) * self.spec.n_members
            row["wall_s"] += time.perf_counter() - t

    TileRunner._run = timed_run

    def undo():
        TileRunner._run = inner

    return levels, undo


def evidence_cost(build, a) -> dict:
    """The same map without and with the evidence, in one process, repeated; the added cost, and the full map's estimate."""
    import json
    import tempfile

    from helijax._analysis.evidence import analyse_batch
    from helijax._analysis.regimes import NEEDS_EVIDENCE, EvidenceFlag
    from helijax._sweep import EVIDENCE_OUTPUTS, OUTPUTS

    if a.repeats < 1:
        raise SystemExit("--repeats must be >= 1")
    # The evidence step's own time, wall and CPU (the tiles run one after the other in this process).
    step = {"wall": 0.0, "cpu": 0.0}
    inner = TileRunner._evidence

    def timed_evidence(self, flat, out):
        t, c = time.perf_counter(), time.process_time()
        try:
            inner(self, flat, out)
        finally:
            step["wall"] += time.perf_counter() - t
            step["cpu"] += time.process_time() - c

    TileRunner._evidence = timed_evidence
    # And the Lyapunov runs' (the map without the evidence), to see where a wall-time gap comes from.
    levels, _ = time_levels()
    if a.analysis == "xla":
        import helijax._analysis.evidence as hev

        native_or_xla = hev.analyse_batch
        hev.analyse_batch = lambda *args, backend="xla", **kw: native_or_xla(*args, backend="xla", **kw)

    def timed(spec, path):
        # Wall time, and the process's CPU time (all its threads): on a shared machine the
        # other users' load swings the wall time; the CPU seconds this work needs swing less.
        step["wall"] = step["cpu"] = 0.0
        levels.clear()
        t, c = time.perf_counter(), time.process_time()
        hj.run_sweep(spec, path, progress=False)
        return {"wall": time.perf_counter() - t, "cpu": time.process_time() - c, "evidence_wall": step["wall"],
                "evidence_cpu": step["cpu"], "lyapunov_wall": sum(r["wall_s"] for r in levels.values())}

    base = build(a.resolution)
    ev = dataclasses.replace(base, outputs=OUTPUTS + EVIDENCE_OUTPUTS)
    backend = resolve_backend(base.backend)
    analysis = "xla" if a.analysis == "xla" else backend
    tmp = tempfile.mkdtemp(prefix="map_fig6c_evidence_")
    # Warm-up, timed apart: both configurations on a 2 x 2 map compile the Lyapunov and evidence
    # kernels (numba, XLA; the caches on disk may already hold them), and the analysis is run
    # once at each batch shape it compiles for (XLA: 8, 16, 32 lanes; native: any).
    warm = {name: timed(dataclasses.replace(s, axes=tuple(hj.Axis.of(x.name, x.values[:2]) for x in s.axes)),
                        os.path.join(tmp, f"warm_{name}.h5"))["wall"] for name, s in (("off", base), ("on", ev))}
    es = ev.evidence_spec()
    dt_s = es.sample_steps(ev.t_measure, ev.dt) * ev.dt
    t = time.perf_counter()
    for n in ((8, 16, 32) if analysis == "xla" else (8,)):
        x = np.sin(np.arange(es.n_samples) * dt_s)[None, :] + np.zeros((n, 1))
        analyse_batch(x, dt_s, es, backend=analysis)
        analyse_batch(x, dt_s, es, f1=np.ones(n), backend=analysis)
    warm["analysis_shapes"] = time.perf_counter() - t
    # A burn-in run of the whole map with the evidence (untimed in the ratios): the first run at
    # the map's own tile shapes compiles what the 2 x 2 map's shapes did not (XLA's per-shape
    # programs), which would otherwise land on whichever arm runs first.
    warm["burn_in_on"] = timed(ev, os.path.join(tmp, "burn_in.h5"))["wall"]
    # Interleaved pairs, the order alternating (off-on, on-off, ...), so a load that drifts
    # over the runs weighs on both arms alike.
    runs = {"off": [], "on": []}
    for r in range(a.repeats):
        for name in (("off", "on") if r % 2 == 0 else ("on", "off")):
            runs[name].append(timed(base if name == "off" else ev, os.path.join(tmp, f"{name}_{r}.h5")))
            print(f"  run {r + 1} {name}: {runs[name][-1]['wall']:.1f} s wall, {runs[name][-1]['cpu']:.1f} CPU s",
                  file=sys.stderr, flush=True)
    d = hj.load(os.path.join(tmp, "on_0.h5"))
    flags = d["regime_evidence"].values.ravel()
    examined = (flags & int(EvidenceFlag.EXAMINED)) != 0
    t_win = float(es.sample_steps(ev.t_measure, ev.dt) * es.n_samples * ev.dt)
    used = d["t_measure_used"].values.ravel()
    windows = int(np.round(np.nansum(used[examined] - ev.t_measure) / t_win))
    off, on = runs["off"], runs["on"]
    # Per pair: the difference of the two runs (noisy: it carries the map's own swing), and the
    # evidence step's own time over the map without it (the evidence alone).
    ratio = {
        "added_wall": [o["wall"] / f["wall"] - 1 for o, f in zip(on, off)],
        "added_cpu": [o["cpu"] / f["cpu"] - 1 for o, f in zip(on, off)],
        "step_wall": [o["evidence_wall"] / f["wall"] for o, f in zip(on, off)],
        "step_cpu": [o["evidence_cpu"] / f["cpu"] for o, f in zip(on, off)],
    }
    med = {k: float(np.median(v)) for k, v in ratio.items()}
    step_wall = float(np.median([o["evidence_wall"] for o in on]))
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores (shared); backend {backend}, evidence analysis {analysis}")
    print(f"Fig. 6c map {base.shape[0]}x{base.shape[1]} = {base.n_points} points, same process, warm kernels, "
          f"{a.repeats} interleaved pairs:")
    print(f"  {'pair':>4} {'off wall':>9} {'on wall':>9} {'off CPU':>9} {'on CPU':>9} {'evidence wall':>14} "
          f"{'evidence CPU':>13} {'Lyapunov wall off/on':>21}")
    for r, (f, o) in enumerate(zip(off, on)):
        print(f"  {r + 1:>4} {f['wall']:9.1f} {o['wall']:9.1f} {f['cpu']:9.1f} {o['cpu']:9.1f} "
              f"{o['evidence_wall']:14.2f} {o['evidence_cpu']:13.2f} "
              f"{f['lyapunov_wall']:10.1f}/{o['lyapunov_wall']:.1f}")
    for k, what in (("added_wall", "wall time added (on - off) / off"), ("added_cpu", "CPU time added"),
                    ("step_wall", "the evidence step's wall time / off"), ("step_cpu", "its CPU time / off CPU")):
        v = 100 * np.asarray(ratio[k])
        print(f"  {what:>38}: median {np.median(v):+.1f} % (min {v.min():+.1f}, max {v.max():+.1f})")
    print(f"  examined {int(examined.sum())} points ({100 * examined.mean():.1f} %), {windows} evidence windows "
          f"of {t_win:.0f} s: {step_wall / max(windows, 1) * 1e3:.0f} ms per window (the step's wall time)")
    print(f"  warm-up (compilation; the caches may have been warm): a 2 x 2 map off {warm['off']:.1f} s, "
          f"on {warm['on']:.1f} s; the analysis at its batch shapes {warm['analysis_shapes']:.1f} s; "
          f"a burn-in run of the whole map with the evidence {warm['burn_in_on']:.1f} s")
    out = {"resolution": a.resolution, "points": base.n_points, "backend": backend, "analysis": analysis,
           "repeats": a.repeats,
           "runs": runs, "ratios": ratio, "median": med, "examined": int(examined.sum()), "windows": windows,
           "window_s": t_win, "s_per_window": step_wall / max(windows, 1), "warmup_s": warm}
    if a.full_map:
        full = hj.load(a.full_map)
        wall = float(full.attrs["wall_time_s"])
        need = int(np.isin(full["regime"].values, [int(r) for r in NEEDS_EVIDENCE]).sum())
        # Windows per examined point: from the re-measure of the map's quasi-periodic points (they
        # include the orbits still converging, which run the whole budget); the periodic and chaotic
        # points of the map are assumed alike.
        rows = json.load(open(a.windows_per_point))["rows"]
        per = float(np.mean([(r["t_measure_used"] - ev.t_measure) / t_win for r in rows
                             if np.isfinite(r["t_measure_used"]) and r["t_measure_used"] > ev.t_measure]))
        est = need * per * step_wall / max(windows, 1)
        print(f"  full map {a.full_map}: {wall:.0f} s without the evidence; {need} points to examine x {per:.2f} "
              f"windows each (from {os.path.basename(a.windows_per_point)}) x {step_wall / max(windows, 1) * 1e3:.0f}"
              f" ms -> ~{est:.0f} s added = ~{100 * est / wall:.0f} % (+ one compilation)")
        out.update({"full_map_wall_s": wall, "full_map_examined": need, "windows_per_point": per,
                    "full_map_added_estimate_s": est, "full_map_added_fraction": est / wall})
    return finish(out, a.json)


if __name__ == "__main__":
    main()
