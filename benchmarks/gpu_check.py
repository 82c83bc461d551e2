"""GPU check: the XLA backend on a GPU, its throughput, and float32 against float64.

The same engine code runs on a GPU unchanged (``pip install "jax[cuda12]"``):
``backend="auto"`` picks XLA there. This script measures, after compilation,

* tangent steps per second for batches of 1e3..1e5 lanes, float32 and float64;
* float32 against float64 on a small Fig. 6c-like grid: regime labels on the
  points float64 calls non-chaotic, and |L1(f32) - L1(f64)| in units of the
  combined standard error.

    python benchmarks/gpu_check.py [--steps 2000] [--k 2] [--json out.json] [--allow-cpu]

Without a GPU it stops with exit code 2 (``--allow-cpu`` runs it on the CPU
devices, to check the script itself).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import helijax as hj
from helijax._paper import CHAOS_Y0
from _common import finish


def throughput(devices, lanes: int, steps: int, k: int, dtype: str) -> dict:
    spec = hj.Benettin(dt=1e-3, t_transient=0.0, t_measure=steps * 1e-3, t_renorm=0.1, n_blocks=2)
    p = hj.HeliParams(I_x=0.29, I_y=0.233, I_z=np.linspace(0.22, 0.25, lanes))
    rng = np.random.default_rng(0)
    y0 = np.asarray(CHAOS_Y0) + 1e-3 * rng.standard_normal((lanes, 5))
    run = lambda: hj.lyapunov_batch(hj.vector_field, y0, p, in_axes=hj.batch_axes(p), k=k, spec=spec,
                                    backend="xla", dtype=dtype, devices=devices)
    t = time.perf_counter()
    run()
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    r = run()
    wall = time.perf_counter() - t
    return {"lanes": lanes, "dtype": dtype, "k": k, "steps": steps, "compile_s": compile_s, "wall_s": wall,
            "tangent_steps_per_s": lanes * steps / wall, "ok": int(np.sum(r.status == 0))}


def agreement(devices, n: int, k: int, backend: str = "xla") -> dict:
    """float32 against float64 on an n x n (I_y, I_z) grid from the origin (I_x = 0.29)."""
    iy, iz = np.meshgrid(np.linspace(0.05, 1.0, n), np.linspace(0.05, 1.0, n), indexing="ij")
    p = hj.HeliParams(I_x=0.29, I_y=iy.ravel(), I_z=iz.ravel())
    spec = hj.Benettin(dt=2e-3, t_transient=200.0, t_measure=200.0, t_renorm=0.1, n_blocks=20, norm_dims=3)
    res = {}
    for dtype in ("float64", "float32"):
        res[dtype] = hj.lyapunov_batch(hj.vector_field, np.zeros((n * n, 5)), p, in_axes=hj.batch_axes(p), k=k,
                                       spec=spec, backend=backend, dtype=dtype, devices=devices,
                                       early_exit=hj.EarlyExit() if backend == "native" else None)
    lab = {d: np.asarray(hj.classify(r)) for d, r in res.items()}
    calm = lab["float64"] != hj.Regime.CHAOTIC
    same = lab["float64"] == lab["float32"]
    both_ok = (res["float64"].status == 0) & (res["float32"].status == 0)
    d = np.abs(res["float32"].exponents[:, 0] - res["float64"].exponents[:, 0])
    se = np.hypot(res["float32"].stderr[:, 0], res["float64"].stderr[:, 0])
    z = d[both_ok] / np.maximum(se[both_ok], 1e-12)
    names = [m.name.lower() for m in hj.Regime]
    differ = [{"I_y": float(iy.ravel()[i]), "I_z": float(iz.ravel()[i]), "float64": names[lab["float64"][i]],
               "float32": names[lab["float32"][i]], "L1_64": float(res["float64"].exponents[i, 0]),
               "L1_32": float(res["float32"].exponents[i, 0]),
               "exit_64": int(res["float64"].exit[i]), "exit_32": int(res["float32"].exit[i])}
              for i in np.flatnonzero(~same)]
    return {"points": n * n, "non_chaotic": int(calm.sum()), "label_differs": differ,
            "label_agreement_non_chaotic": float(same[calm].mean()) if calm.any() else float("nan"),
            "label_agreement_all": float(same.mean()), "max_abs_dL1": float(np.max(d[both_ok])),
            "frac_within_3se": float(np.mean(z <= 3.0)),
            "worst": {"I_y": float(iy.ravel()[both_ok][np.argmax(z)]), "I_z": float(iz.ravel()[both_ok][np.argmax(z)]),
                      "dL1": float(d[both_ok][np.argmax(z)]), "z": float(np.max(z))}}


def main(argv=None) -> dict:
    import jax

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--k", type=int, default=2)
    ap.add_argument("--lanes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--grid", type=int, default=24, help="points per axis of the float32/float64 grid")
    ap.add_argument("--json", default=None)
    ap.add_argument("--allow-cpu", action="store_true")
    a = ap.parse_args(argv)
    try:
        devices = jax.devices("gpu")
    except RuntimeError:
        devices = []
    if not devices:
        if not a.allow_cpu:
            print("gpu_check: no GPU visible to JAX (pip install 'jax[cuda12]'); --allow-cpu to run on CPU",
                  file=sys.stderr)
            raise SystemExit(2)
        devices = jax.devices("cpu")
    print(f"devices: {len(devices)} x {devices[0].device_kind}")
    rows = [throughput(devices, n, a.steps, a.k, dt) for n in a.lanes for dt in ("float64", "float32")]
    print(f"{'lanes':>8} {'dtype':>8} {'compile s':>10} {'wall s':>8} {'tangent-steps/s':>16}")
    for r in rows:
        print(f"{r['lanes']:>8} {r['dtype']:>8} {r['compile_s']:>10.2f} {r['wall_s']:>8.3f} "
              f"{r['tangent_steps_per_s']:>16.3e}")
    agr = agreement(devices, a.grid, max(a.k, 2))
    print(f"float32 vs float64 on {agr['points']} points: labels agree on {agr['label_agreement_non_chaotic']:.1%} of "
          f"the {agr['non_chaotic']} non-chaotic points ({agr['label_agreement_all']:.1%} of all); "
          f"max |dL1| = {agr['max_abs_dL1']:.3g}, {agr['frac_within_3se']:.1%} within 3 s.e.; worst {agr['worst']}")
    return finish({"device": devices[0].device_kind, "rows": rows, "float32_vs_float64": agr}, a.json)


if __name__ == "__main__":
    main()
