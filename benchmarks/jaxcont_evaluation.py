"""The dependency check of issue 13: jaxcont on E1 continued along I_z, against helijax's own eigenvalue checks.

At I_x = 0.29, I_y = 0.55 the stable equilibrium E1 (found at I_z = 0.5) is
continued by jaxcont's public API (``jaxcont.continuation`` with
``Fold()``/``Hopf()`` events) down to I_z = 0.01 and up to 1. Each event
jaxcont reports is checked against an independent test: the eigenvalues of
the helijax Jacobian (numpy ``eigvals``) on jaxcont's own branch points,
``det J`` for a fold and the real part of the crossing pair for a Hopf point,
must change sign between the branch points around it, and the refined state
must be an equilibrium (``max|f| < 1e-10``) with an eigenvalue on the axis.

    python benchmarks/jaxcont_evaluation.py
"""

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import helijax as hj


def main() -> None:
    import jaxcont as jc

    p = hj.HeliParams(I_x=0.29, I_y=0.55, I_z=0.5)
    y0 = hj.find_equilibria(p, n_starts=512).stable()[0]

    def f(u, iz, _):
        return hj.vector_field(0.0, u, eqx.tree_at(lambda q: q.I_z, p, iz))

    prob = jc.bif_problem(f, y0, 0.5)
    for span in ((0.5, 0.01), (0.5, 1.0)):
        t0 = time.perf_counter()
        r = jc.continuation(prob, p_span=span, events=[jc.Fold(), jc.Hopf()],
                            settings=jc.ContinuationPar(ds=0.01, ds_max=0.5, max_steps=3000, newton_tol=1e-12))
        wall = time.perf_counter() - t0
        b = r.branch
        res = float(jnp.max(jnp.abs(jax.vmap(lambda u, q: f(u, q, None))(b.states, b.params))))
        J = np.asarray(jax.vmap(lambda u, q: jax.jacfwd(lambda v: f(v, q, None))(u))(b.states, b.params))
        ev = np.linalg.eigvals(J)
        print(f"span {span}: {b.n_valid} points, I_z in [{float(b.params.min()):.6f}, {float(b.params.max()):.6f}], "
              f"max|f| {res:.1e}, {wall:.1f} s (compile included)")
        for e in r.events:
            i, j = e.index
            if e.kind == "fold":
                t_i, t_j = np.prod(ev[i]).real, np.prod(ev[j]).real
                extra = ""
            else:
                cplx = lambda w: w[np.abs(w.imag) > 1e-6]
                k = np.argmin(np.abs(cplx(ev[i]).real))
                t_i = cplx(ev[i]).real[k]
                t_j = cplx(ev[j]).real[np.argmin(np.abs(cplx(ev[j]).real))]
                extra = f" l1 {e.info['l1']:+.3g} ({e.info['criticality']}), omega0 {e.info['omega0']:.4f}"
            u = jnp.asarray(e.u)
            fe = float(jnp.max(jnp.abs(f(u, e.p, None))))
            w = np.linalg.eigvals(np.asarray(jax.jacfwd(lambda v: f(v, e.p, None))(u)))
            near = float(np.min(np.abs(w.real if e.kind == "hopf" else np.abs(w))))
            print(f"  jaxcont {e.kind:<5} I_z = {e.p:.10f}  bracket [{float(b.params[i]):.7f}, {float(b.params[j]):.7f}]"
                  f"  helijax test values {t_i:+.3e} -> {t_j:+.3e} ({'sign change' if t_i * t_j < 0 else 'NO sign change'})"
                  f"  |f| {fe:.1e}  min |{'Re l' if e.kind == 'hopf' else 'l'}| {near:.1e}"
                  f"  |omega_z| {abs(float(u[2])):.1f}  stable-side {bool(np.all(ev[i].real < 0))}{extra}")
        # helijax's own continuation of the same branch, for comparison
        hb = hj.continue_equilibrium(hj.vector_field, y0, p, "I_z", span, ds=0.01, ds_max=0.5, max_steps=3000,
                                     max_norm=1e4)
        for e in hb.events:
            print(f"  helijax {e.kind:<5} I_z = {e.parameter:.10f}  coefficient {e.coefficient:+.4g}"
                  f"{'' if e.kind != 'hopf' else f' ({e.criticality}), omega0 {e.frequency:.4f}'}  refined {e.refined}")


if __name__ == "__main__":
    main()
