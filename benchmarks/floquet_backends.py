"""The Floquet output's cycle search on its two Newton backends, side by side on the same lanes (issue 27).

    python benchmarks/floquet_backends.py --map fig6c.h5 [--lanes N] [--json benchmarks/results_floquet_backends.json]

The lanes are the examined points (``floquet_status`` >= 0) of a stored Fig. 6c map made with the ``floquet``
output (e.g. ``helijax reproduce --full``'s ``data/fig6c_inertia_map.h5``), from their stored final states,
labels, evidence and period hints. :func:`helijax._bifurcation.floquet.floquet_outputs` runs them with
``backend="native"`` (the host Newton on :mod:`helijax._native.flow`) and ``backend="xla"`` (the vmapped
loop), each twice in this process: the first call pays the compiles, the second is the warm time. Printed:
both times and their ratio, and how far the two agree (statuses, regimes, verdicts, max|mu|, periods).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import h5py
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "sweeps"))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import helijax as hj  # noqa: E402
from helijax._bifurcation.floquet import floquet_outputs  # noqa: E402
from helijax._sweep.scripts import load_sweep_script  # noqa: E402
from _common import finish  # noqa: E402


def lanes_of(path: str, n: int | None, seed: int = 0):
    with h5py.File(path, "r") as fh:
        res = len(fh["I_y"])
        st = fh["floquet_status"][:].ravel()
        flat = np.flatnonzero(st >= 0)
        if n is not None and n < len(flat):
            flat = np.sort(np.random.default_rng(seed).choice(flat, n, replace=False))
        n_state = fh["final_state"].shape[-1]
        get = lambda k, *s: fh[k][:].reshape(-1, *s)[flat]  # noqa: E731
        data = dict(Y=get("final_state", n_state), reg=get("regime_exponents"),
                    ev=np.maximum(get("regime_evidence"), 0), hint=1.0 / get("frequency", fh["frequency"].shape[-1])[:, 0])
    return res, flat, data


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", required=True, help="a Fig. 6c map file with the floquet output")
    ap.add_argument("--lanes", type=int, default=None, help="a random sample of the examined lanes (default: all)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if not os.path.exists(a.map):
        raise SystemExit(f"--map: no file {a.map!r}")
    res, flat, d = lanes_of(a.map, a.lanes)
    spec = load_sweep_script(os.path.join(HERE, "..", "sweeps", "fig6c_inertia_map.py"))(res)
    _, pv = spec.point_inputs(flat)
    params = spec.make_params(**pv)
    t_end = spec.t_transient + spec.t_measure
    out, times = {}, {}
    for backend in ("native", "xla"):
        times[backend] = []
        for _ in range(2):
            t, c = time.perf_counter(), time.process_time()
            out[backend] = floquet_outputs(spec.model.field, d["Y"], params, d["reg"], in_axes=hj.batch_axes(params),
                                           evidence=d["ev"], t=t_end, h_max=spec.dt, period_hint=d["hint"],
                                           backend=backend)
            times[backend].append((time.perf_counter() - t, time.process_time() - c))
    n, x = out["native"], out["xla"]
    both = (n["floquet_status"] == 0) & (x["floquet_status"] == 0)
    agree = {"lanes": int(len(flat)), "status_equal": int(np.sum(n["floquet_status"] == x["floquet_status"])),
             "regime_equal": int(np.sum(n["regime"] == x["regime"])),
             "verdict_equal": int(np.sum(n["floquet_verdict"] == x["floquet_verdict"])),
             "converged_both": int(both.sum()),
             "max_abs_mu_diff": float(np.max(np.abs(n["floquet_max_abs"][both] - x["floquet_max_abs"][both])))
             if both.any() else None,
             "max_rel_period_diff": float(np.max(np.abs(n["floquet_period"][both] / x["floquet_period"][both] - 1)))
             if both.any() else None}
    print(f"{len(flat)} examined lanes of {a.map} ({res} x {res} map)")
    print(f"{'backend':8s} {'first call (s)':>15s} {'warm wall (s)':>14s} {'warm CPU (s)':>13s}")
    for b, ((w1, _), (w2, c2)) in times.items():
        print(f"{b:8s} {w1:15.2f} {w2:14.2f} {c2:13.2f}")
    ratio = times["xla"][1][0] / times["native"][1][0]
    print(f"warm wall, xla / native: {ratio:.1f}x")
    print(f"agreement: statuses {agree['status_equal']}/{len(flat)}, regimes {agree['regime_equal']}/{len(flat)}, "
          f"verdicts {agree['verdict_equal']}/{len(flat)}; max |d max|mu|| {agree['max_abs_mu_diff']:.2e}, "
          f"max relative d period {agree['max_rel_period_diff']:.2e} over {agree['converged_both']} cycles")
    return finish({"benchmark": "floquet_backends", "map": a.map, "resolution": res,
                   "times": {b: {"first_wall_s": v[0][0], "first_cpu_s": v[0][1], "warm_wall_s": v[1][0],
                                 "warm_cpu_s": v[1][1]} for b, v in times.items()},
                   "warm_ratio_xla_over_native": ratio, "agreement": agree}, a.json)


if __name__ == "__main__":
    main()
