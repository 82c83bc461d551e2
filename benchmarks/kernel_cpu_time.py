"""CPU time per lane-step of the Lyapunov kernel, one thread: a before/after comparison that other
processes' load barely moves (wall-clock rates on a shared 2-core machine scatter by 40 %).

The Sect. 3.2 chaotic points of benchmarks/throughput.py (Table 1, CHAOS_Y0, I_z in [0.2799, 0.2801]),
RK4 dt = 1e-3 s, QR every 100 steps, early exits off; best of three timed runs after a compiling one.
Compare two versions side by side by running it under each one's source tree:

    for v in OLD NEW; do PYTHONPATH=$v python benchmarks/kernel_cpu_time.py --backend native --k 5; done
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ["HELIJAX_THREADS"] = "1"  # before helijax: the native kernel's thread count

import numpy as np

import helijax as hj
import jax
from helijax._paper import CHAOS_Y0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("native", "xla"), default="native")
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--lanes", type=int, default=None, help="default 512 native, 128 XLA")
    ap.add_argument("--steps", type=int, default=None, help="default 10000 native, 2000 XLA")
    a = ap.parse_args()
    L = a.lanes or (512 if a.backend == "native" else 128)
    steps = a.steps or (10000 if a.backend == "native" else 2000)
    p = hj.HeliParams(I_z=np.linspace(0.2799, 0.2801, L))
    spec = hj.Benettin(dt=1e-3, t_transient=0.0, t_measure=steps * 1e-3, t_renorm=0.1, n_blocks=4)
    y0 = np.tile(CHAOS_Y0, (L, 1))

    def run():
        hj.lyapunov_batch(hj.vector_field, y0, p, in_axes=hj.batch_axes(p), k=a.k, spec=spec, backend=a.backend,
                          threads=1, devices=jax.local_devices()[:1])

    run()
    best = float("inf")
    for _ in range(3):
        t = time.process_time()
        run()
        best = min(best, time.process_time() - t)
    print(json.dumps({"backend": a.backend, "k": a.k, "lanes": L, "steps": steps,
                      "ns_cpu_per_lane_step": best / (L * steps) * 1e9, "helijax": os.path.dirname(hj.__file__)}))


if __name__ == "__main__":
    main()
