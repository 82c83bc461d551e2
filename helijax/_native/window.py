"""The evidence window in native code: a state-only RK4 kernel that records one observable (the CPU path of
:func:`helijax._analysis.evidence.record`).

The window integrates the state alone over one t_measure and keeps every ``sample_steps``-th
value of one component. In XLA that loop costs about as much per step as the native Lyapunov
kernel's step *with* tangents; here it is the native backend's own machinery (:mod:`.kernel`,
:mod:`.codegen`): JAX derives the RK4 step of the field, its jaxpr becomes straight-line scalar
code with the branch-free math of :mod:`.vecmath`, and numba runs a chunk of W lanes in
lockstep, one loop over the chunk's lanes per RK4 step, on every core (``templates/window.py.tmpl``).

The semantics are :func:`helijax._analysis.evidence.record`'s: the time of step j is
``t0 + j dt``; a lane whose state is non-finite at a sample is frozen at its last good sample
(status NONFINITE) and its later samples are NaN. The arithmetic is the native kernel's (FMA
contraction, vectorised sin/cos/exp), so the series equals XLA's to rounding, not bit for bit
(a chaotic orbit's series therefore parts from XLA's after a while, as two runs of the
Lyapunov kernel on the two backends do).
"""

from __future__ import annotations


import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from . import codegen as cg
from . import kernel as nat
from .._status import Status

_lock = threading.Lock()
_built: dict[Any, tuple[Any, list[int]]] = {}


#: Bump when the template's numerics change (the text is part of the cache key anyway).
VERSION = "window-1"


def build(f: Callable, n: int, dtype: str, args, in_axes) -> tuple[Any, list[int]]:
    """Compile (or fetch) the recording kernel of field ``f``; returns (kernel, per-lane leaf ids).

    Raises :class:`~helijax._native.codegen.Unsupported` where the field's jaxpr has a
    primitive the transcription does not cover (the caller then uses XLA).
    """
    # As _native.build: unswept Python zeros are baked into the code.
    return nat.build_cached(_built, _lock, _source, f, n, dtype, args, in_axes)


def _source(f, n, dtype, leaves, tree, axes, lane_ids) -> str:
    import jax
    import jax.numpy as jnp

    from . import vecmath as _vecmath
    from .._tangent import rk4_step

    jdt = jnp.dtype(dtype)
    shapes = nat.lane_shapes(leaves, axes, lane_ids)

    def state_step(t, dt, y, *lv):
        full = list(leaves)
        for i, v in zip(lane_ids, lv):
            full[i] = v
        return rk4_step(f, t, y, jax.tree_util.tree_unflatten(tree, full), dt)

    sc = jax.ShapeDtypeStruct((), jdt)
    with jax.ensure_compile_time_eval():
        jp = jax.make_jaxpr(state_step)(sc, sc, jax.ShapeDtypeStruct((n,), jdt),
                                        *[jax.ShapeDtypeStruct(sh, jdt) for sh in shapes])
    em = cg.Emitter(functions=nat._VECTOR_MATH)
    p_arrays = [cg.names(f"p{j}", sh) for j, sh in enumerate(shapes)]
    p_names = [x for arr in p_arrays for x in arr.ravel().tolist()]
    em.invariant.update(p_names)
    em.invariant.add("dt")
    y_in = cg.names("y", (n,))
    body = em.new_block()
    outs = cg.transcribe(em, jp.jaxpr, jp.consts, [np.array("t", dtype=object), np.array("dt", dtype=object),
                                                    y_in, *p_arrays])
    code = cg.dce(body + [nat._tuple_assign(y_in.ravel(), outs[0].ravel())])
    prelude = cg.dce(em.prelude, needed=cg.used_names(code))

    W = nat.lane_width(dtype)
    cols = list(p_names) + [line.split(" = ", 1)[0] for line in prelude]
    # Rows of the chunk buffer: state, invariants, start times, last good state.
    OY = 0
    OC = OY + n * W
    OT = OC + max(len(cols), 1) * W
    OGY = OT + W
    size = OGY + n * W
    ys = [f"y_{i}" for i in range(n)]
    Yl = [f"S[{OY + i * W} + l]" for i in range(n)]
    suffix = "64" if np.dtype(dtype) == np.float64 else "32"
    return nat.template("window.py.tmpl").format(
        version=VERSION, vm_hash=nat._file_hash(_vecmath),
        vm_imports=", ".join(f"{fn}{suffix} as v{fn}" for fn in ("sin", "cos", "tanh", "exp", "log")),
        dtype=dtype, W=W, n=n, size=size, OY=OY, OT=OT, OGY=OGY,
        load_p=nat._indent([f"{p} = P[lane, {i}]" for i, p in enumerate(p_names)], 4),
        prelude=nat._indent(prelude, 4), cols=", ".join(cols or ["dt"]),
        store_c=nat._indent([f"S[{OC + i * W} + l] = c[{i}]" for i in range(len(cols))], 8),
        state_step=nat._lane_block(code, [f"{y} = {v}" for y, v in zip(ys, Yl)],
                                   [f"{v} = {y}" for y, v in zip(ys, Yl)], {c: i for i, c in enumerate(cols)},
                                   16, W, OC),
        all_finite=" and ".join(f"np.isfinite({y})" for y in Yl), NONFINITE=int(Status.NONFINITE),
    )


def record(f: Callable, y0: np.ndarray, args, in_axes, t0: np.ndarray, dt: float, sample_steps: int,
           n_samples: int, observable: int, *, dtype: str = "float64", threads: int | None = None):
    """:func:`helijax._analysis.evidence.record` for a batch of lanes, in native code.

    Arguments:
        f: the vector field.
        y0: the start states (L, n).
        args: the field's parameters, batched along ``in_axes``.
        in_axes: the batch axes of ``args`` (None: shared by all lanes).
        t0: each lane's start time (L,).
        dt: the RK4 step.
        sample_steps: steps between samples.
        n_samples: how many samples.
        observable: the component recorded.

    Returns ``(series (L, n_samples), final states (L, n), status (L,))`` as NumPy arrays.
    """
    y0 = np.ascontiguousarray(np.asarray(y0, dtype=dtype))
    L, n = y0.shape
    kern, lane_ids = build(f, n, dtype, args, in_axes)
    leaves, _, axes = nat.flatten_args(args, in_axes)
    P = nat.lane_params(leaves, axes, lane_ids, L, dtype)
    T0 = np.ascontiguousarray(np.broadcast_to(np.asarray(t0, dtype), (L,)))
    F = np.dtype(dtype).type
    out_x = np.empty((L, n_samples), dtype)
    out_y = np.empty((L, n), dtype)
    out_status = np.zeros(L, np.int32)
    W = nat.lane_width(dtype)
    threads = threads or nat.default_threads()
    n_chunks = threads * -(-L // (threads * W))
    argv = (W, y0, P, T0, F(dt), int(sample_steps), int(n_samples), int(observable), out_x, out_y, out_status)
    chunk = -(-L // n_chunks)  # this kernel runs one chunk of <= W lanes in lockstep
    nat._parallel(kern, [min(chunk, L - lo) for lo in range(0, L, chunk)], threads, argv)
    return out_x, out_y, out_status
