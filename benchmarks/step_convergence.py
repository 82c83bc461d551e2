"""Step-size convergence of the Lyapunov spectrum on the chaotic orbit near E2.

Why the default RK4 step is dt = 1e-3 s: a chaotic orbit's L1 from one run has
a statistical error of ~0.1 after 500 s, which hides a step-size bias. Here an
ensemble of initial conditions spread over the attractor is run at each step,
so the ensemble mean's error is ~sqrt(N) smaller and the bias shows.

    python benchmarks/step_convergence.py [--members 32] [--t-measure 500] [--json out.json]
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import helijax as hj  # noqa: E402
from _common import finish  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=32)
    ap.add_argument("--t-measure", type=float, default=500.0)
    ap.add_argument("--steps", type=float, nargs="+", default=[0.01, 0.005, 0.002, 0.001, 0.0005])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    p = hj.HeliParams()
    # Spread members over the attractor: one long orbit from the paper's start.
    traj = hj.simulate(p, jnp.array([-54.0, -0.7, 4.0, 2.0, 6.0]), t1=300.0 + 10.0 * a.members,
                       saveat=300.0 + 10.0 * np.arange(a.members), solver="dopri8", rtol=1e-10, atol=1e-10)
    y0s = traj.ys
    rows = []
    for dt in a.steps:
        run = jax.jit(jax.vmap(lambda y: hj.lyapunov_spectrum(hj.vector_field, y, p, dt=dt, t_transient=50.0,
                                                             t_measure=a.t_measure)))
        t = time.perf_counter()
        r = run(y0s)
        r.exponents.block_until_ready()
        wall = time.perf_counter() - t
        ok = np.asarray(r.status) == 0
        lam = np.asarray(r.exponents)[ok]
        mean = lam.mean(0)
        sem = lam.std(0, ddof=1) / np.sqrt(len(lam))
        rows.append({"dt": dt, "members": int(ok.sum()), "mean": mean.tolist(), "sem": sem.tolist(),
                     "sum_mean": float(lam.sum(1).mean()), "wall_s": wall})
        print(f"dt={dt:<7g} N={ok.sum():3d}  L1={mean[0]:.4f}±{sem[0]:.4f}  L2={mean[1]:+.4f}±{sem[1]:.4f}  "
              f"L3={mean[2]:.4f}  L4={mean[3]:.4f}  L5={mean[4]:.4f}  sum={lam.sum(1).mean():.8f}  ({wall:.1f}s)")
    return finish({"t_measure": a.t_measure, "rows": rows}, a.json)


if __name__ == "__main__":
    main()
