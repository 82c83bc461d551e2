"""The Fig. 6c map's quasi-periodic and undetermined points re-decided by the Floquet multipliers (issue 22).

    python benchmarks/floquet_fig6c.py [--map fig6c_floquet_map.h5] [--resolution 200] [--reuse]
                                       [--floquet-out F.h5] [--json benchmarks/results_floquet_fig6c.json]

1. The map: ``sweeps/fig6c_inertia_map.py``'s spec at ``--resolution`` (I_x = 0.29, (I_y, I_z) in
   [0.01, 1]^2, RK4 dt = 2e-3, 500 s + 500 s from the origin, k = 3), with the evidence outputs and the
   ``floquet`` output (the script asks for them), the tiles' evidence and Floquet steps timed inside the
   same run (wall and CPU: side by side, under the same load). ``--reuse`` takes an existing ``--map``
   file and its stored wall time.
2. A map written without the ``floquet`` output gets the same step afterwards (``helijax.refloquet_file``:
   the evidence window run again to find where it leaves each orbit, then the cycle search and the rule of
   ``helijax._bifurcation.floquet``).
3. The counts before and after among the points the map's evidence left quasi-periodic or undetermined
   (periodic / quasi-periodic (torus) / undetermined, with Wilson 95 % intervals), the share that
   stays undetermined (issue 22's target: at most 10 %) and what those show (chaos-like evidence, still
   converging, other), the Floquet step's time against the map's (target: less), and two checks of the
   multipliers: their change under 4x the steps and a 100x tighter Newton tolerance (the rule's margin
   must exceed it), and ln max|mu| / T against the map's L2 on the attracting cycles.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections import Counter

import h5py
import jax.numpy as jnp
import numpy as np

import helijax as hj
from helijax._bifurcation.floquet import MARGIN_FLOOR, STEPS
from helijax._bifurcation.shooting import CycleStatus
from helijax._report.floquet import refloquet_file, regime_counts
from helijax._store import stored_config
from helijax._sweep.scripts import load_sweep_script
from helijax._sweep.spec import EVIDENCE_OUTPUTS
from _common import cpu_model, finish

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "sweeps", "fig6c_inertia_map.py")
R = hj.Regime


def make_map(path: str, resolution: int, floquet: bool = True) -> dict:
    """The map with the evidence and (``floquet``) the Floquet output computed in its tiles; the wall times of
    the tiles' evidence and Floquet steps measured inside the same run (side by side, same load)."""
    from helijax._sweep.tiles import TileRunner

    spec = load_sweep_script(SCRIPT)(resolution)
    want = tuple(spec.outputs) + tuple(o for o in EVIDENCE_OUTPUTS + ("floquet",) * floquet if o not in spec.outputs)
    spec = dataclasses.replace(spec, outputs=tuple(o for o in want if floquet or o != "floquet"))
    spent = {"evidence": 0.0, "floquet": 0.0, "evidence_cpu": 0.0, "floquet_cpu": 0.0}
    saved = {k: getattr(TileRunner, "_" + k) for k in ("evidence", "floquet")}

    def timed(name):
        def step(self, *a):
            t, c = time.perf_counter(), time.process_time()
            try:
                return saved[name](self, *a)
            finally:
                spent[name] += time.perf_counter() - t
                spent[name + "_cpu"] += time.process_time() - c
        return step
    for k in saved:
        setattr(TileRunner, "_" + k, timed(k))
    c0 = time.process_time()
    try:
        s = hj.run_spec(spec, path, progress=False, config_text=open(SCRIPT, encoding="utf-8").read())
    finally:
        for k, v in saved.items():
            setattr(TileRunner, "_" + k, v)
    if not s["complete"]:
        raise SystemExit(f"{path}: the map did not complete")
    return {"wall_s": float(s["wall_s"]), "cpu_s": time.process_time() - c0, "evidence_s": spent["evidence"],
            "floquet_s": spent["floquet"], "evidence_cpu_s": spent["evidence_cpu"], "floquet_cpu_s": spent["floquet_cpu"]}


def floquet_view(path: str):
    """A map's own Floquet output in the layout of :func:`refloquet_file`'s Dataset (``regime_before``: the label
    the evidence gave, before the multipliers)."""
    from helijax._report.evidence import evidence_label

    d = hj.load(path)
    dims = list(d["regime"].dims)
    fq = d[[v for v in d.data_vars if v.startswith("floquet_") or v in ("regime", "cycle_convergence_time")]]
    fq = fq.transpose(*dims)
    fq["regime_before"] = (dims, np.asarray(evidence_label(d.transpose(*dims, ...))))
    return fq


def margin_check(path: str, fq, n_sample: int, seed: int) -> dict:
    """max|mu| of a sample of converged cycles solved again at the kernel's steps and with 4x the steps (tol 1e-10),
    and at the kernel's steps with tol 1e-12: the changes the rule's margin must cover. The kernel's own values
    of the cycles within REFINE_BAND of 1 are its refined ones (2x the steps), so the sample is compared with
    its own recomputation at the kernel's steps, not with the stored values."""
    cfg = stored_config(path)
    d = hj.load(path)
    dims = list(d["regime"].dims)
    st = fq["floquet_status"].transpose(*dims).values.ravel()
    ok = np.flatnonzero(st == CycleStatus.CONVERGED)
    if not len(ok):
        return {}
    pick = np.sort(np.random.default_rng(seed).choice(ok, min(n_sample, len(ok)), replace=False))
    grid = np.meshgrid(*[d[x].values for x in dims], indexing="ij")
    sw = {x: jnp.asarray(g.ravel()[pick]) for x, g in zip(dims, grid)}
    p = hj.HeliParams(**{**cfg["params"], **sw})
    fs = d["final_state"].transpose(*dims, "state").values.reshape(-1, 5)[pick]
    T = fq["floquet_period"].transpose(*dims).values.ravel()[pick]
    out = {}
    base = STEPS * 2 ** np.maximum(0, np.ceil(np.log2(T / (STEPS * cfg["dt"])))).astype(int)

    def solve(factor, tol):
        mu = np.full(len(pick), np.nan)
        for s in np.unique(base):
            g = np.flatnonzero(base == s)
            c = hj.find_cycles(hj.vector_field, fs[g], hj.HeliParams(**{**cfg["params"], **{
                x: v[g] for x, v in sw.items()}}), in_axes=hj.batch_axes(p), period_guess=T[g],
                steps=int(s * factor), tol=tol)
            mu[g] = np.where(np.asarray(c.status) == CycleStatus.CONVERGED, np.asarray(c.max_multiplier), np.nan)
        return mu
    mu0 = solve(1, 1e-10)
    for label, (factor, tol) in (("steps_x4", (4, 1e-10)), ("tol_1e-12", (1, 1e-12))):
        dmu = np.abs(solve(factor, tol) - mu0)
        out[label] = {"n": int(np.sum(np.isfinite(dmu))), "max_change": float(np.nanmax(dmu)),
                      "median_change": float(np.nanmedian(dmu))}
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="fig6c_floquet_map.h5", help="the map file (written unless --reuse)")
    ap.add_argument("--resolution", type=int, default=200, help="points per axis (default %(default)s)")
    ap.add_argument("--reuse", action="store_true", help="reuse --map and its stored wall time")
    ap.add_argument("--floquet-out", default=None, help="write the Floquet Dataset here (a new file)")
    ap.add_argument("--sample", type=int, default=200, help="cycles re-solved for the margin check")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; load average before: {os.getloadavg()[0]:.1f}")
    steps = None
    if a.reuse:
        if not os.path.isfile(a.map):
            raise SystemExit(f"--reuse: no such map file {a.map}")
        with h5py.File(a.map, "r") as h:
            t_map = float(h.attrs["wall_time_s"])
    else:
        if os.path.exists(a.map):
            raise SystemExit(f"{a.map} exists: pass --reuse, or another --map")
        steps = make_map(a.map, a.resolution)
        t_map = steps["wall_s"]
    cfg = stored_config(a.map)
    n = len(cfg["axes"]["I_y"])
    inline = "floquet" in cfg["outputs"]
    print(f"map {a.map}: {n} x {len(cfg['axes']['I_z'])}, wall {t_map:.1f} s"
          f"{' (stored)' if a.reuse else ''}; evidence outputs: {'regime_evidence' in cfg['outputs']}; "
          f"floquet output: {inline}")
    load0 = os.getloadavg()[0]
    t, c = time.perf_counter(), time.process_time()
    if inline:  # the map's own Floquet output, computed in its tiles
        fq = floquet_view(a.map)
        t_fq = steps["floquet_s"] if steps else float("nan")
    else:  # a map written without it: the post-pass
        fq = refloquet_file(a.map, a.floquet_out)
        t_fq = time.perf_counter() - t
    cpu_fq = steps["floquet_cpu_s"] if steps else time.process_time() - c
    load1 = os.getloadavg()[0]
    before = fq["regime_before"].values.ravel()
    after = fq["regime"].values.ravel()
    status = fq["floquet_status"].values.ravel()
    verdict = fq["floquet_verdict"].values.ravel()
    examined = status >= 0
    qu = np.isin(before, [R.QUASI_PERIODIC, R.UNDETERMINED])
    per = before == R.PERIODIC
    name = lambda c: R(int(c)).name.lower()  # noqa: E731
    vnames = {0: "no cycle", 1: "attracting", 2: "complex-unstable", 3: "real-unstable", 4: "marginal"}

    print(f"\nThe Floquet step: {int(examined.sum())} points examined ({int(qu.sum())} quasi-periodic or "
          f"undetermined, {int(per.sum())} periodic), {t_fq:.1f} s wall, {cpu_fq:.1f} s CPU (compile included; load average "
          f"{load0:.1f} -> {load1:.1f}); the map: {t_map:.1f} s; ratio {t_fq / t_map:.2f}")
    print(f"\n  {'map label':>15} -> {'multipliers':<15} {'points':>6}   what the search found")
    table = []
    for (b, e), cnt in sorted(Counter(zip(before[examined], after[examined])).items(), key=lambda kv: -kv[1]):
        m = examined & (before == b) & (after == e)
        why = Counter(vnames[int(v)] if v else CycleStatus.describe(s) for v, s in zip(verdict[m], status[m]))
        print(f"  {name(b):>15} -> {name(e):<15} {cnt:>6}   " + ", ".join(f"{k} {v}" for k, v in why.most_common()))
        table.append({"before": name(b), "after": name(e), "points": int(cnt), "found": dict(why)})
    counts = regime_counts(before, after, qu)
    print(f"\n  The map's quasi-periodic and undetermined points (n = {counts['n']}), shares with Wilson 95 %:")
    for label in ("before", "after"):
        print(f"    {label:>6}: " + "; ".join(f"{k} {v['count']} ({100 * v['share']:.1f} % "
                                          f"[{100 * v['wilson95'][0]:.1f}, {100 * v['wilson95'][1]:.1f}])"
                                          for k, v in counts[label].items()))
    und = counts["after"].get("undetermined", {"count": 0, "share": 0.0, "wilson95": [0.0, 0.0]})
    print(f"  stay undetermined: {100 * und['share']:.1f} % [{100 * und['wilson95'][0]:.1f}, "
          f"{100 * und['wilson95'][1]:.1f}] (target <= 10 %): {'met' if und['share'] <= 0.1 else 'NOT met'}")
    # What the points left undetermined show: the evidence's flags (chaos-like: a broadband spectrum and the
    # 0-1 test's K > 0.5; still converging; else), and their exponents.
    d0 = hj.load(a.map)
    dims0 = list(d0["regime"].dims)
    flags = np.maximum(d0["regime_evidence"].transpose(*dims0).values.ravel(), 0) if "regime_evidence" in d0 else None
    left = qu & (after == R.UNDETERMINED)
    why_left = {}
    if flags is not None:
        E = hj.EvidenceFlag
        chaos = left & ((flags & int(E.BROADBAND)) > 0) & ((flags & int(E.CHAOS_01)) > 0)
        conv = left & ~chaos & ((flags & int(E.CONVERGING)) > 0)
        L1 = d0["lyapunov"].transpose(*dims0, "exponent").values.reshape(-1, d0.sizes["exponent"])[:, 0]
        why_left = {"chaos_like": int(chaos.sum()), "converging": int(conv.sum()),
                    "other": int((left & ~chaos & ~conv).sum()),
                    "chaos_like_L1_positive": int((chaos & (L1 > 0)).sum())}
        print(f"  left undetermined: {why_left['chaos_like']} chaos-like (broadband spectrum and 0-1 K > 0.5; "
              f"{why_left['chaos_like_L1_positive']} with L1 > 0, inside the zero band), {why_left['converging']} "
              f"still converging, {why_left['other']} other")
    print(f"  Floquet step {t_fq:.1f} s vs map {t_map:.1f} s (target: less): {'met' if t_fq < t_map else 'NOT met'}"
          + ("" if not steps else f"; inside the same run: evidence {steps['evidence_s']:.1f} s, Floquet "
             f"{steps['floquet_s']:.1f} s = {100 * steps['floquet_s'] / t_map:.1f} % of the map's wall time"))

    # Checks of the multipliers.
    mc = margin_check(a.map, fq, a.sample, a.seed)
    for k, v in mc.items():
        print(f"  max|mu| again with {k}: change max {v['max_change']:.2e}, median {v['median_change']:.2e} over "
              f"{v['n']} cycles (the rule's margin floor: {MARGIN_FLOOR:g})")
    d = hj.load(a.map)
    dims = list(d["regime"].dims)
    L = d["lyapunov"].transpose(*dims, "exponent").values.reshape(-1, d.sizes["exponent"])
    se = d["lyapunov_stderr"].transpose(*dims, "exponent").values.reshape(-1, d.sizes["exponent"])
    att = verdict == 1
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.log(fq["floquet_max_abs"].values.ravel()) / fq["floquet_period"].values.ravel()
    band = 3 * se[:, 1] + 3 / cfg["t_measure"]
    agree = att & (np.abs(rate - L[:, 1]) <= band)
    print(f"  attracting cycles whose ln max|mu| / T lies within the zero band of the map's L2: "
          f"{int(agree.sum())} of {int(att.sum())}")
    conv = fq["cycle_convergence_time"].values.ravel()[att & qu]
    if conv.size:
        print(f"  convergence time -T/ln max|mu| of the quasi-periodic/undetermined points found periodic: median "
              f"{np.median(conv):.0f} s, 90th percentile {np.percentile(conv, 90):.0f} s (the map measures 500 s)")
    out = {"benchmark": "floquet_fig6c", "map": os.path.abspath(a.map), "resolution": n, "reused": a.reuse,
           "map_wall_s": t_map, "floquet_wall_s": t_fq, "ratio": t_fq / t_map, "inline": inline,
           "floquet_cpu_s": cpu_fq,
           "steps_in_run": steps, "evidence_rerun_s": float(fq.attrs.get("evidence_rerun_s", 0.0)),
           "load_average": [load0, load1], "examined": int(examined.sum()), "quasi_or_undetermined": counts,
           "periodic_examined": int(per.sum()), "table": table, "stay_undetermined": und,
           "targets": {"undetermined_le_10pc": bool(und["share"] <= 0.1), "faster_than_map": bool(t_fq < t_map)},
           "margin_check": mc, "margin_floor": MARGIN_FLOOR, "left_undetermined": why_left,
           "l2_agreement": {"attracting": int(att.sum()), "within_band": int(agree.sum())},
           "convergence_time_s": {"median": float(np.median(conv)) if conv.size else None,
                                  "p90": float(np.percentile(conv, 90)) if conv.size else None}}
    return finish(out, a.json)


if __name__ == "__main__":
    main()
