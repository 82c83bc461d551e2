"""``map_fig6c.py --adaptive`` (issue 27): the adaptive Fig. 6c map against brute force, in one process."""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import time

import numpy as np

import helijax as hj
from helijax._analysis.regimes import Regime
from helijax._engine import resolve_backend
from helijax._sweep import TileRunner
from _common import cpu_model, finish


def _timed(spec, path, lanes):
    """Wall and CPU time of one sweep, and the lanes its tiles integrated (dt refinement reruns included)."""
    inner = TileRunner._run

    def counted(self, flat, level=0):
        lanes[level] = lanes.get(level, 0) + len(flat)
        return inner(self, flat, level)

    TileRunner._run = counted
    try:
        t, c = time.perf_counter(), time.process_time()
        hj.run_sweep(spec, path, progress=sys.stderr.isatty())
        return time.perf_counter() - t, time.process_time() - c
    finally:
        TileRunner._run = inner


def near_computed_chaos(brute: np.ndarray, reg: np.ndarray, computed: np.ndarray) -> np.ndarray:
    """Brute-force chaotic cells with no computed chaotic cell of the adaptive map within one cell (8-neighbourhood)."""
    ch = int(Regime.CHAOTIC)
    hit = (reg == ch) & computed
    pad = np.pad(hit, 1)
    near = np.zeros_like(hit)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            near |= pad[1 + di:1 + di + hit.shape[0], 1 + dj:1 + dj + hit.shape[1]]
    return np.argwhere((brute == ch) & ~near)


def round_table(ds) -> list[dict]:
    """Per refinement round: the points it computed (of them guard samples) and the guard's mismatches."""
    level, comp = ds.level.values.ravel(), ds.computed.values.ravel()
    guard = {int(r): (int(p), int(m)) for r, p, m in np.asarray(ds.refinement_guard.values)} \
        if "refinement_guard" in ds else {}
    rows = []
    for r in range(int(ds.attrs["adaptive_rounds"])):
        at = (comp > 0) & (level == r)
        rows.append({"round": r, "computed": int(at.sum()), "guard": guard.get(r, (0, 0))[0],
                     "mismatches": guard.get(r, (0, 0))[1]})
    return rows


def print_round_table(rows: list[dict], n_points: int) -> None:
    print(f"  {'round':>5} {'computed':>9} {'of them guard':>14} {'guard mismatches':>17}")
    for r in rows:
        print(f"  {r['round']:>5} {r['computed']:>9} {r['guard']:>14} {r['mismatches']:>17}")
    tot = sum(r["computed"] for r in rows)
    print(f"  {'all':>5} {tot:>9} {sum(r['guard'] for r in rows):>14} {sum(r['mismatches'] for r in rows):>17}"
          f"   ({100 * tot / n_points:.2f} % of {n_points} points)")


def check_map(build, a) -> dict:
    """``--check FILE``: recompute ``--check-sample`` random cells of a finished adaptive map on their own (the
    sweep's settings, no adaptivity), timed apart from the map, and compare their regime labels."""
    ds = hj.load(a.check)
    if "computed" not in ds:
        raise SystemExit(f"{a.check} is not an adaptive map (no 'computed' dataset)")
    n = len(ds[ds.regime.dims[0]])
    spec = build(n)
    mine_cfg = {k: v for k, v in spec.config().items() if k != "adaptive"}
    import json

    theirs = {k: v for k, v in json.loads(ds.attrs["config_json"]).items() if k != "adaptive"}
    if json.dumps(mine_cfg, sort_keys=True, default=str) != json.dumps(theirs, sort_keys=True, default=str):
        raise SystemExit(f"{a.check} was not written by this script's {n} x {n} spec (its config differs)")
    out = {"file": a.check, "resolution": n, "points": spec.n_points}
    out["check"] = _check_sample(spec, ds.regime.values, ds.computed.values > 0, a.check_sample or 2000, a.seed)
    return finish(out, a.json)


def _check_sample(spec, reg, computed, sample: int, seed: int) -> dict:
    names = [r.name.lower() for r in Regime]
    rng = np.random.default_rng(seed)
    flat = np.sort(rng.choice(spec.n_points, size=sample, replace=False))
    runner = TileRunner(spec)
    runner(flat[:1])  # the kernel loaded (compilation) before the clock starts
    t = time.perf_counter()
    got = np.concatenate([runner(flat[i:i + runner.tile_size])["regime"]
                          for i in range(0, len(flat), runner.tile_size)])
    wall_c = time.perf_counter() - t
    mine = reg.ravel()[flat]
    comp = computed.ravel()[flat]
    agree = mine == got
    print(f"  check: {sample} random cells on their own ({wall_c:.0f} s): agreement "
          f"{100 * agree.mean():.2f} % (computed cells {100 * agree[comp].mean() if comp.any() else float('nan'):.2f} "
          f"% of {int(comp.sum())}, inherited {100 * agree[~comp].mean() if (~comp).any() else float('nan'):.2f} % "
          f"of {int((~comp).sum())})")
    return {"sample": sample, "wall_s": wall_c, "agreement": float(agree.mean()),
            "agreement_computed": float(agree[comp].mean()) if comp.any() else None,
            "agreement_inherited": float(agree[~comp].mean()) if (~comp).any() else None,
            "differ": [{"flat": int(f), "adaptive": names[m], "alone": names[g], "computed": bool(c)}
                       for f, m, g, c in zip(flat, mine, got, comp) if m != g]}


def adaptive_compare(build, a) -> dict:
    if a.check:
        return check_map(build, a)
    spec = build(a.resolution)
    ref = hj.Refinement(coarse=a.coarse, compare="regime", guard=a.guard, seed=a.seed)
    ad = dataclasses.replace(spec, adaptive=ref)
    tmp = tempfile.mkdtemp(prefix="map_fig6c_adaptive_")
    target = a.map_out or os.path.join(tmp, "adaptive.h5")
    if os.path.exists(target):
        raise SystemExit(f"{target} exists: remove it (the map is timed from scratch)")
    # Warm-up of both (numba / XLA compilation at the batch shapes both use), timed apart.
    small = build(2 * a.coarse + 1)
    t = time.perf_counter()
    _timed(small, os.path.join(tmp, "warm_brute.h5"), {})
    _timed(dataclasses.replace(small, adaptive=ref), os.path.join(tmp, "warm_adaptive.h5"), {})
    warm = time.perf_counter() - t
    lanes_a: dict = {}
    wall_a, cpu_a = _timed(ad, target, lanes_a)
    da = hj.load(target)
    reg = da.regime.values
    computed = da.computed.values > 0
    names = [r.name.lower() for r in Regime]
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores (shared with other users); "
          f"backend {resolve_backend(spec.backend)}")
    print(f"Fig. 6c map {spec.shape[0]} x {spec.shape[1]} = {spec.n_points} points; adaptive coarse {a.coarse}, "
          f"guard {a.guard}; warm-up {warm:.1f} s")
    n_comp = int(computed.sum())
    print(f"  adaptive: {wall_a:.1f} s wall, {cpu_a:.1f} CPU s; {n_comp} points computed "
          f"({100 * n_comp / spec.n_points:.1f} %), lanes integrated {lanes_a}; guard mismatches "
          f"{da.attrs.get('adaptive_guard_mismatches')} of {da.attrs.get('adaptive_guard_points')}; "
          f"file {target}")
    rounds = round_table(da)
    print_round_table(rounds, spec.n_points)
    out = {"resolution": a.resolution, "points": spec.n_points, "coarse": a.coarse, "guard": a.guard,
           "warmup_s": warm, "adaptive": {"wall_s": wall_a, "cpu_s": cpu_a, "computed": n_comp,
                                          "lanes_by_dt_level": {str(k): v for k, v in lanes_a.items()},
                                          "guard_points": int(da.attrs.get("adaptive_guard_points", 0)),
                                          "guard_mismatches": int(da.attrs.get("adaptive_guard_mismatches", 0)),
                                          "rounds": int(da.attrs["adaptive_rounds"]), "by_round": rounds,
                                          "file": target,
                                          "regimes": {n: int(np.sum(reg == r)) for n, r in zip(names, Regime)}},
           "shared_machine": True}
    if not a.no_brute:
        lanes_b: dict = {}
        wall_b, cpu_b = _timed(spec, os.path.join(tmp, "brute.h5"), lanes_b)
        db = hj.load(os.path.join(tmp, "brute.h5"))
        brute = db.regime.values
        same = reg == brute
        missed = near_computed_chaos(brute, reg, computed)
        ratio_pts = sum(lanes_b.values()) / max(sum(lanes_a.values()), 1)
        bitwise = bool(np.array_equal(da.lyapunov.values[computed], db.lyapunov.values[computed], equal_nan=True))
        print(f"  brute force: {wall_b:.1f} s wall, {cpu_b:.1f} CPU s; lanes integrated {lanes_b}")
        print(f"  labels equal at {100 * same.mean():.3f} % of cells ({int((~same).sum())} differ: "
              f"{int((~same & computed).sum())} computed, {int((~same & ~computed).sum())} inherited)")
        print(f"  brute-force chaotic cells: {int((brute == Regime.CHAOTIC).sum())}; not within one cell of a "
              f"computed chaotic cell (missed): {len(missed)}")
        print(f"  points integrated: {ratio_pts:.2f}x fewer; wall time {wall_b / wall_a:.2f}x less; CPU time "
              f"{cpu_b / cpu_a:.2f}x less; computed cells bitwise equal to brute force: {bitwise}")
        diff = [{"I_y": float(spec.axes[0].values[i]), "I_z": float(spec.axes[1].values[j]),
                 "adaptive": names[reg[i, j]], "brute": names[brute[i, j]], "computed": int(da.computed.values[i, j])}
                for i, j in np.argwhere(~same)]
        out["brute"] = {"wall_s": wall_b, "cpu_s": cpu_b, "lanes_by_dt_level": {str(k): v for k, v in lanes_b.items()},
                        "regimes": {n: int(np.sum(brute == r)) for n, r in zip(names, Regime)}}
        out.update({"agreement": float(same.mean()), "differ": diff,
                    "brute_chaotic": int((brute == Regime.CHAOTIC).sum()),
                    "missed_chaotic": [[float(spec.axes[0].values[i]), float(spec.axes[1].values[j])]
                                       for i, j in missed],
                    "points_ratio": ratio_pts, "wall_ratio": wall_b / wall_a, "cpu_ratio": cpu_b / cpu_a,
                    "computed_bitwise_equal": bitwise})
    if a.check_sample:
        out["check"] = _check_sample(spec, reg, computed, a.check_sample, a.seed)
    return finish(out, a.json)
