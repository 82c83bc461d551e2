"""The variational flow in native code: ``steps`` RK4 steps of a state, its Jacobian and its derivative in the
step's length, for a batch of lanes (the CPU path of the Newton shooting, :mod:`helijax._bifurcation.shooting`).

A Newton step of the shooting needs ``phi_T(x)``, ``d phi_T / dx`` (the monodromy) and ``d phi_T / dT`` of the
discrete flow, ``N`` RK4 steps of length ``T / N``. In XLA the forward-mode Jacobian through the RK4 loop costs
about 1.3 us per lane and step on this project's 2-core machine (a vmapped loop of small ops), hundreds of times
the native Lyapunov kernel's tangent step. Here the same derivatives come from the native machinery
(:mod:`.kernel`, :mod:`.codegen`): the period is made a state, ``z = (y, T)`` with ``dz/ds = (T f(t, y), 0)`` on
``s in [0, 1]``, whose RK4 step ``1 / N`` is RK4 on ``f`` with step ``T / N`` (the stages agree term by term), and
the RK4 step of the variational system ``(f(z), J(z) Q)`` is the Jacobian of that RK4 step (Runge-Kutta methods
commute with linearisation). So the tangents from the identity are the exact Jacobian of the discrete map in
``(x, T)``, which XLA's ``jax.jacfwd`` computes, to rounding; Newton converges quadratically on either.

The field is evaluated at the fixed time ``t`` (the shooting's autonomous flow). NumPy in, NumPy out; a field
the transcription does not cover raises :class:`~helijax._native.codegen.Unsupported` (the caller uses XLA).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from . import codegen as cg
from . import kernel as nat

_lock = threading.Lock()
_built: dict[Any, tuple[Any, list[int]]] = {}

#: Bump when the template's numerics change (the text is part of the cache key anyway).
VERSION = "flow-1"


def build(f: Callable, n: int, dtype: str, args, in_axes) -> tuple[Any, list[int]]:
    """Compile (or fetch) the variational-flow kernel of field ``f``; returns (kernel, per-lane leaf ids)."""
    return nat.build_cached(_built, _lock, _source, f, n, dtype, args, in_axes)


def _source(f, n, dtype, leaves, tree, axes, lane_ids) -> str:
    import jax
    import jax.numpy as jnp

    from . import vecmath as _vecmath
    from .._tangent import rk4_step

    jdt = jnp.dtype(dtype)
    shapes = nat.lane_shapes(leaves, axes, lane_ids)

    m = n + 1

    def tan_step(t, dt, z, Q, *lv):
        full = list(leaves)
        for i, v in zip(lane_ids, lv):
            full[i] = v
        a = jax.tree_util.tree_unflatten(tree, full)

        def aug(s, u, aa):  # the period as a state; the field at the fixed time t
            return jnp.concatenate([u[n] * f(t, u[:n], aa), jnp.zeros((1,), u.dtype)])
        return rk4_step(nat.jacobian_tangent_field(aug, m, dtype), jnp.zeros((), dt.dtype), (z, Q), a, dt)

    sc = jax.ShapeDtypeStruct((), jdt)
    with jax.ensure_compile_time_eval():
        jp = jax.make_jaxpr(tan_step)(sc, sc, jax.ShapeDtypeStruct((m,), jdt), jax.ShapeDtypeStruct((m, m), jdt),
                                      *[jax.ShapeDtypeStruct(sh, jdt) for sh in shapes])
    em = cg.Emitter(functions=nat._VECTOR_MATH)
    p_arrays = [cg.names(f"p{j}", sh) for j, sh in enumerate(shapes)]
    p_names = [x for arr in p_arrays for x in arr.ravel().tolist()]
    em.invariant.update(p_names)
    em.invariant.add("dt")
    z_in, q_in = cg.names("y", (m,)), cg.names("q", (m, m))
    body = em.new_block()
    # The identity's literals folded in the tangent code (as the Lyapunov kernel's tangent step).
    em.fold_zeros = True
    outs = cg.transcribe(em, jp.jaxpr, jp.consts, [np.array("t", dtype=object), np.array("dt", dtype=object),
                                                    z_in, q_in, *p_arrays])
    em.fold_zeros = False
    code = cg.dce(body + [nat._tuple_assign(np.concatenate([z_in.ravel(), q_in.ravel()]),
                                            np.concatenate([outs[0].ravel(), outs[1].ravel()]))])
    prelude = cg.dce(em.prelude, needed=cg.used_names(code))

    W = nat.lane_width(dtype)
    cols = list(p_names) + [line.split(" = ", 1)[0] for line in prelude]
    # Rows of the chunk buffer: state, tangents, invariants.
    OY = 0
    OQ = OY + m * W
    OC = OQ + m * m * W
    size = OC + max(len(cols), 1) * W
    zs, qs = z_in.ravel().tolist(), q_in.ravel().tolist()
    loads = [f"{y} = S[{OY + i * W} + l]" for i, y in enumerate(zs)] + \
        [f"{q} = S[{OQ + i * W} + l]" for i, q in enumerate(qs)]
    stores = [f"S[{OY + i * W} + l] = {y}" for i, y in enumerate(zs)] + \
        [f"S[{OQ + i * W} + l] = {q}" for i, q in enumerate(qs)]
    suffix = "64" if np.dtype(dtype) == np.float64 else "32"
    return nat.template("flow.py.tmpl").format(
        version=VERSION, vm_hash=nat._file_hash(_vecmath),
        vm_imports=", ".join(f"{fn}{suffix} as v{fn}" for fn in ("sin", "cos", "tanh", "exp", "log")),
        dtype=dtype, W=W, m=m, size=size, OY=OY, OQ=OQ,
        load_p=nat._indent([f"{p} = P[lane, {i}]" for i, p in enumerate(p_names)], 4),
        prelude=nat._indent(prelude, 4), cols=", ".join(cols or ["dt"]),
        store_c=nat._indent([f"S[{OC + i * W} + l] = c[{i}]" for i in range(len(cols))], 8),
        tan_step=nat._lane_block(code, loads, stores, {c: i for i, c in enumerate(cols)}, 12, W, OC),
    )


def variational_flow(f: Callable, x: np.ndarray, T: np.ndarray, args, in_axes, *, t: float, steps: int,
                     dtype: str = "float64", threads: int | None = None):
    """``steps`` RK4 steps of length ``T / steps`` from ``x``, with the Jacobian of that discrete map.

    Arguments:
        f: the vector field ``f(t, y, args)``, evaluated at the fixed time ``t``.
        x: the start states (L, n).
        T: each lane's time span (L,), the shooting's period.
        args: the field's parameters, batched along ``in_axes`` (None: shared by all lanes).
        steps: the RK4 steps over ``T``.

    Returns ``(y (L, n), d y / d x (L, n, n), d y / d T (L, n))`` as NumPy arrays.
    """
    x = np.asarray(x, dtype=dtype)
    L, n = x.shape
    kern, lane_ids = build(f, n, dtype, args, in_axes)
    leaves, _, axes = nat.flatten_args(args, in_axes)
    P = nat.lane_params(leaves, axes, lane_ids, L, dtype)
    Z0 = np.ascontiguousarray(np.concatenate([x, np.asarray(T, dtype).reshape(L, 1)], axis=1))
    F = np.dtype(dtype).type
    out_z = np.empty((L, n + 1), dtype)
    out_q = np.empty((L, n + 1, n + 1), dtype)
    W = nat.lane_width(dtype)
    threads = threads or nat.default_threads()
    chunk = -(-L // (threads * -(-L // (threads * W))))  # a chunk of <= W lanes runs in lockstep
    argv = (W, Z0, P, F(t), F(1.0 / steps), int(steps), out_z, out_q)
    nat._parallel(kern, [min(chunk, L - lo) for lo in range(0, L, chunk)], threads, argv)
    return out_z[:, :n], out_q[:, :n, :n], out_q[:, :n, n]
