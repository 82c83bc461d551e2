"""The native CPU backend: Benettin's algorithm on blocks of lanes refilling W slots, in SIMD loops.

XLA:CPU evaluates a vmapped RK4 step as a dozen separate loops over the batch,
each re-reading the state and recomputing shared subexpressions; a point-step
then costs several hundred ns. Here JAX still derives everything (the RK4
step of ``f`` and of its tangent system ``J(y) Q``, J's columns by ``jax.jvp``,
see :func:`jacobian_tangent_field`), but the
resulting jaxpr is transcribed to straight-line scalar code (:mod:`helijax._native.codegen`),
and numba compiles a kernel that runs a block of lanes on W slots: each
RK4 step (and each QR step) is one loop over the slots, with the state,
tangents and invariants of the slots in one small buffer (structure of
arrays, in L1) and sin/cos/tanh/exp/log the branch-free arithmetic of
:mod:`helijax._native.vecmath`, so LLVM vectorises the loop (W/8 or W/16 lanes per
instruction). Between QR steps each lane is checked on its own (blow-up,
sink, run-away); a lane that stops writes its results and its slot takes
the next lane of the block (the transient's queue first, then the queue of
lanes the transient left running), so slots compute for finished lanes
only at a block's end. Threads take blocks in turn, large ones first
(:func:`block_sizes`). Every lane runs the same instructions at its own
step and time, so its result does not depend on its batch, block, slot,
the lanes beside it or the thread count, bit for bit.

The numerics follow :func:`._lyapunov._benettin`: same steps, same time
formula, same block statistics; QR is modified Gram-Schmidt (``|R_jj|`` equal
to Householder's up to rounding). Compiled kernels are cached on disk under
a hash of their text, which names the template version and the hashes of
``_vecmath`` and ``_lanes``: a change to any of them compiles afresh.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from . import codegen as cg
from .._rules import EARLY_DOMINANCE, EARLY_LATE_SLOPE, EARLY_Z_SIGMA, SINK_TOL
from .._status import Status
from .._runtime import cpu_cores

#: Early-exit codes per lane (``LyapunovResult.exit``).
EXIT_NONE, EXIT_SINK, EXIT_UNBOUNDED = 0, 1, 2
_lock = threading.Lock()
Unsupported = cg.Unsupported
_kernels: dict[str, Any] = {}


def available() -> bool:
    """True where numba is importable (the native backend can run)."""
    return importlib.util.find_spec("numba") is not None


def cache_dir() -> str:
    d = os.environ.get("HELIJAX_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "helijax")
    d = os.path.join(d, "native")
    try:
        os.makedirs(d, exist_ok=True)
        if os.access(d, os.W_OK):
            return d
    except OSError:
        pass
    d = os.path.join(tempfile.gettempdir(), "helijax-native")
    os.makedirs(d, exist_ok=True)
    return d


def _indent(lines: list[str], n: int) -> str:
    pad = " " * n
    return "\n".join(pad + line for line in lines) if lines else pad + "pass"


def flatten_args(args, in_axes):
    """Leaves of ``args``, their tree and their lane axes (None: shared by all lanes)."""
    import jax

    leaves, tree = jax.tree_util.tree_flatten(args)
    if in_axes is None:
        axes = [None] * len(leaves)
    else:
        axes = jax.tree_util.tree_leaves(in_axes, is_leaf=lambda x: x is None)
        if len(axes) != len(leaves):
            axes = jax.tree_util.tree_flatten(in_axes, is_leaf=lambda x: x is None)[0]
        if len(axes) != len(leaves):
            raise ValueError("in_axes does not match the structure of args")
    return leaves, tree, axes


def build(f: Callable, n: int, k: int, dtype: str, args, in_axes) -> tuple[Any, list[int], bool]:
    """Compile (or fetch) the kernel for field ``f``; returns (kernel, per-lane leaf ids, autonomous)."""
    vector_bits()  # before numba's first compilation in this process
    leaves, tree, axes, lane_ids, baked = lane_leaves(args, in_axes)
    key = (f, n, k, dtype, tree, baked)
    with _lock:
        hit = _built.get(key)
    if hit is None:
        hit = _build(f, n, k, dtype, leaves, tree, axes, lane_ids)
        with _lock:
            _built[key] = hit
    return hit


_built: dict[Any, tuple[Any, list[int], bool]] = {}


def lane_leaves(args, in_axes):
    """``(leaves, tree, axes, lane_ids, baked)``: which leaves are per-lane inputs, and the key of the rest.

    Every leaf is a per-lane input except unswept Python zeros: a literal
    zero lets the field drop what it multiplies (the open loop skips the
    tanh feedback and its time dependence). So one kernel serves every
    parameter set with the same zeros, compiled once and cached on disk, and
    a point alone runs the very code (and bits) it runs inside a sweep.
    """
    leaves, tree, axes = flatten_args(args, in_axes)
    lane_ids = [i for i, (x, a) in enumerate(zip(leaves, axes))
                if a is not None or not isinstance(x, (int, float, np.integer, np.floating)) or x != 0]
    baked = tuple((type(leaves[i]).__name__, float(leaves[i])) if i not in lane_ids
                  else ("lane", np.shape(leaves[i])[1:] if axes[i] is not None else np.shape(leaves[i]))
                  for i in range(len(leaves)))
    return leaves, tree, axes, lane_ids, baked


def build_cached(built: dict, lock, source: Callable, f: Callable, n: int, dtype: str, args, in_axes):
    """``(kernel, per-lane leaf ids)`` of the text ``source(f, n, dtype, leaves, tree, axes, lane_ids)``, compiled
    once per field, state size, dtype and baked constants (the state-only and flow kernels' ``build``)."""
    vector_bits()  # before numba's first compilation in this process
    leaves, tree, axes, lane_ids, baked = lane_leaves(args, in_axes)
    key = (f, n, dtype, tree, baked)
    with lock:
        hit = built.get(key)
    if hit is None:
        hit = (_compile(source(f, n, dtype, leaves, tree, axes, lane_ids)), lane_ids)
        with lock:
            built[key] = hit
    return hit


def lane_shapes(leaves, axes, lane_ids) -> list[tuple[int, ...]]:
    """Each per-lane input's shape within a lane; :class:`Unsupported` for a leaf that is not floating point
    (the lane inputs are floats in the kernel: an integer, a case index, would change meaning)."""
    shapes = []
    for i in lane_ids:
        x = np.asarray(leaves[i])
        if not np.issubdtype(x.dtype, np.floating) and not isinstance(leaves[i], float):
            raise cg.Unsupported(f"argument leaf {i} is not floating point ({x.dtype})")
        shapes.append(x.shape[1:] if axes[i] is not None else x.shape)
    return shapes


def lane_params(leaves, axes, lane_ids, L: int, dtype: str) -> np.ndarray:
    """The per-lane inputs as one (L, p) array: a lane-axis leaf by rows, a shared one broadcast."""
    cols = []
    for i in lane_ids:
        x = np.asarray(leaves[i], dtype=dtype)
        cols.append(x.reshape(L, -1) if axes[i] is not None else np.broadcast_to(x.ravel(), (L, x.size)))
    return np.ascontiguousarray(np.concatenate(cols, axis=1) if cols else np.zeros((L, 0), dtype))


def _build(f, n, k, dtype, leaves, tree, axes, lane_ids):
    import jax
    import jax.numpy as jnp

    from .._tangent import rk4_step

    jdt = jnp.dtype(dtype)

    def with_leaves(lane_vals):
        full = list(leaves)
        for i, v in zip(lane_ids, lane_vals):
            full[i] = v
        return jax.tree_util.tree_unflatten(tree, full)

    def lane_shape(i):
        x = np.asarray(leaves[i])
        return x.shape[1:] if axes[i] is not None else x.shape

    lane_avals = [jax.ShapeDtypeStruct(lane_shape(i), jdt) for i in lane_ids]
    g = jacobian_tangent_field(f, n, dtype)

    def state_step(t, dt, y, *lv):
        return rk4_step(f, t, y, with_leaves(lv), dt)

    def tan_step(t, dt, y, Q, *lv):
        return rk4_step(g, t, (y, Q), with_leaves(lv), dt)

    def field(t, y, *lv):
        return f(t, y, with_leaves(lv))

    sc = jax.ShapeDtypeStruct((), jdt)
    yv = jax.ShapeDtypeStruct((n,), jdt)
    Qv = jax.ShapeDtypeStruct((n, k), jdt)
    with jax.ensure_compile_time_eval():
        j_state = jax.make_jaxpr(state_step)(sc, sc, yv, *lane_avals)
        j_tan = jax.make_jaxpr(tan_step)(sc, sc, yv, Qv, *lane_avals)
        j_field = jax.make_jaxpr(field)(sc, yv, *lane_avals)

    em = cg.Emitter(functions=_VECTOR_MATH)
    p_names = []
    p_arrays = []
    for j, i in enumerate(lane_ids):
        shp = lane_shape(i)
        arr = cg.names(f"p{j}", shp)
        p_arrays.append(arr)
        p_names.extend(arr.ravel().tolist())
    em.invariant.update(p_names)
    em.invariant.add("dt")
    y_in = cg.names("y", (n,))
    q_in = cg.names("q", (n, k))
    t_sym = np.array("t", dtype=object)
    dt_sym = np.array("dt", dtype=object)

    def block(jp, ins, fold_zeros=False):
        body = em.new_block()
        em.fold_zeros = fold_zeros
        outs = cg.transcribe(em, jp.jaxpr, jp.consts, ins)
        em.fold_zeros = False
        return body, outs

    b_state, o_state = block(j_state, [t_sym, dt_sym, y_in, *p_arrays])
    state_code = b_state + [_tuple_assign(y_in.ravel(), o_state[0].ravel())]
    # The Jacobian's unit-vector literals folded away in the tangent step only (the state
    # and field code keep IEEE semantics for literal zeros).
    b_tan, o_tan = block(j_tan, [t_sym, dt_sym, y_in, q_in, *p_arrays], fold_zeros=True)
    tan_code = b_tan + [_tuple_assign(np.concatenate([y_in.ravel(), q_in.ravel()]),
                                      np.concatenate([o_tan[0].ravel(), o_tan[1].ravel()]))]
    b_field, o_field = block(j_field, [t_sym, y_in, *p_arrays])
    fmax = ", ".join(f"abs({x})" for x in o_field[0].ravel())
    field_code = b_field + [f"fmax = max({fmax})" if n > 1 else f"fmax = {fmax}"]
    state_code, tan_code, field_code = (cg.dce(c) for c in (state_code, tan_code, field_code))
    prelude = cg.dce(em.prelude, needed=cg.used_names(state_code + tan_code + field_code))
    autonomous = not any("t" in cg.used_names([line]) for line in field_code)
    src = _driver_source(n, k, dtype, p_names, prelude, state_code, tan_code, field_code)
    kern = _compile(src)
    return kern, lane_ids, autonomous


def jacobian_tangent_field(f: Callable, n: int, dtype) -> Callable:
    """The variational system ``(dy, dQ) = (f(y), J(y) Q)`` with J built once per evaluation.

    ``_lyapunov.tangent_field`` applies ``jax.linearize``'s map to each of the k
    columns of Q, so every column repeats the chain rule (``Q_m (cos a q_a) cos b``:
    two products per column). Here J's columns are ``jax.jvp`` along the unit
    vectors (literal constants, which an Emitter with ``fold_zeros`` folds, leaving
    the structural non-zeros of J) and the tangents are ``J @ Q``: a column costs one
    multiply-add per non-zero of J. The same derivatives, summed in another order:
    agreement with ``tangent_field`` is to rounding.
    """
    import jax
    import jax.numpy as jnp

    eye = np.eye(n, dtype=dtype)

    def g(t, state, args):
        y, Q = state
        fy = f(t, y, args)
        cols = [jax.jvp(lambda u: f(t, u, args), (y,), (eye[i],))[1] for i in range(n)]
        return fy, jnp.stack(cols, axis=1) @ Q

    return g


def _tuple_assign(targets, values) -> str:
    t = ", ".join(targets)
    v = ", ".join(values)
    return f"{t}, = {v},"


def _compile(src: str):
    key = hashlib.sha256(src.encode()).hexdigest()[:20]
    with _lock:
        if key in _kernels:
            return _kernels[key]
        d = cache_dir()
        path = os.path.join(d, f"k_{key}.py")
        if not os.path.exists(path):
            tmp = path + f".{os.getpid()}.tmp"
            with open(tmp, "w") as fh:
                fh.write(src)
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(f"helijax_native_k_{key}", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
        _kernels[key] = mod.drive
        return mod.drive


#: Bump when the template's numerics change (the text is part of the cache key anyway).
#: lanes-2: per-block means of y and |y|; lanes-3: tangents as J @ Q; lanes-4: refilled slots;
#: lanes-5: fastmath given on every helper, as they inherited it from their kernel (_vecmath._JIT).
TEMPLATE_VERSION = "lanes-5"

@functools.cache
def template(name: str) -> str:
    """The text of ``templates/NAME`` with its '#@include FILE' lines expanded and its '##' lines dropped."""
    lines = []
    for line in (Path(__file__).parent / "templates" / name).read_text(encoding="utf-8").splitlines(keepends=True):
        if line.startswith("#@include "):
            lines.append(template(line.split(None, 1)[1].strip()))
        elif not line.startswith("##"):
            lines.append(line)
    return "".join(lines)

#: numpy/libm calls the lane loops replace by the branch-free functions of ``_vecmath``.
_VECTOR_MATH = {"sin": "vsin({0})", "cos": "vcos({0})", "tanh": "vtanh({0})", "exp": "vexp({0})",
                "log": "vlog({0})", "logistic": "(F(1.0) / (F(1.0) + vexp(-{0})))"}


def vector_bits() -> int:
    """The SIMD width (bits) the lane loops compile to in this process: the CPU's widest by default.

    The first call sets it, process-wide, through numba's ``prefer-256-bit``
    feature: 512 bits on an AVX-512 CPU, 256 with ``HELIJAX_AVX512=0``. Left to
    itself, LLVM's tuning picks 256 bits on Intel's AVX-512 CPUs (seen on
    ``emeraldrapids``) and 512 on AMD Zen 5 (``znver5``), so the width would
    follow the machine's brand. The width changes speed, not bits: results
    are bitwise equal at 256 and 512 bits and at W = 8 and 16 (tested, and in
    benchmarks/vector_width.py and the Fig. 6c map). numba fixes the width
    when its code generator is created (by the first ``@njit`` anywhere), so
    where that came first, or where the user set
    NUMBA_CPU_FEATURES / NUMBA_CPU_NAME, helijax sets nothing and reads the
    width off a compiled probe loop; a RuntimeWarning says when an explicit
    HELIJAX_AVX512 came too late. Call it before numba's first compilation.
    """
    if not _width:
        _width.append(_set_width())
    return _width[0]


_width: list[int] = []


def _set_width() -> int:
    import llvmlite.binding as llvm
    import numba.core.config as nconfig

    try:
        feats = llvm.get_host_cpu_features()
    except RuntimeError:
        feats = None
    has512 = feats is not None and bool(feats.get("avx512f")) and bool(feats.get("avx512dq"))
    asked = os.environ.get("HELIJAX_AVX512")
    want = 512 if has512 and asked != "0" else 256
    if has512 and not _codegen_exists() and nconfig.CPU_FEATURES is None and nconfig.CPU_NAME is None:
        nconfig.CPU_FEATURES = feats.flatten() + (",-prefer-256-bit" if want == 512 else ",+prefer-256-bit")
        return want
    got = _probe_width()
    if asked is not None and has512 and got != want:
        import warnings

        warnings.warn(f"HELIJAX_AVX512={asked} has no effect: numba's code generator was set up before "
                      f"helijax's first kernel (or NUMBA_CPU_FEATURES / NUMBA_CPU_NAME are set); the lane loops "
                      f"compile to {got}-bit vectors (the same bits, another speed)", RuntimeWarning, stacklevel=3)
    return got


def _probe_width() -> int:
    """The vector width numba's code generator gives a lane loop, read off the assembly of a small one."""
    import numba

    @numba.njit(cache=False, fastmath={"contract"})
    def axpy(a, x, y):
        for i in range(x.size):
            y[i] = a * x[i] + y[i]

    x = np.ones(64)
    axpy(2.0, x, x.copy())
    asm = "".join(axpy.inspect_asm().values())
    return 512 if "zmm" in asm else 256 if "ymm" in asm else 128


def _codegen_exists() -> bool:
    """Whether numba's code generator (and with it the vector width) is set up in this process."""
    from numba.core.registry import cpu_target

    return cpu_target.__dict__.get("_toplevel_target_context") is not None  # a cached property, set on first use


def lane_width(dtype: str) -> int:
    """Slots (lanes one kernel call runs at once): two vectors' worth at the loops' width (HELIJAX_LANES overrides).

    A multiple of the vector length keeps every slot in the vector body (no scalar remainder).
    """
    env = os.environ.get("HELIJAX_LANES")
    if env:
        return max(1, int(env))
    return 2 * vector_bits() // (64 if np.dtype(dtype) == np.float64 else 32)


def _file_hash(module) -> str:
    with open(module.__file__, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()[:16]


def _lane_block(code: list[str], loads: list[str], stores: list[str], cols: dict[str, int], ind: int,
                W: int, oc: int, ot: int | None = None) -> str:
    """The body of a lane loop: load the lane's state and the invariants ``code`` reads, run it, store.

    ``ot``: the buffer row of each slot's time, loaded as ``t`` where the code reads it (None: ``t`` is a scalar).
    """
    used = cg.used_names(code)
    cload = [f"{name} = S[{oc + i * W} + l]" for name, i in cols.items() if name in used]
    tload = [f"t = S[{ot} + l]"] if ot is not None and "t" in used else []
    return _indent(tload + loads + cload + code + stores, ind)


def _driver_source(n, k, dtype, p_names, prelude, state_code, tan_code, field_code) -> str:
    from . import lanes as _lanes
    from . import vecmath as _vecmath

    W = lane_width(dtype)
    cols = list(p_names) + [ln.split(" = ", 1)[0] for ln in prelude]
    # Offsets of the rows of the slots' buffer S (state, tangents, invariants, logs, last good state, time).
    OY = 0
    OQ = OY + n * W
    OC = OQ + n * k * W
    OLG = OC + max(len(cols), 1) * W
    OGY = OLG + k * W
    OT = OGY + n * W
    size = OT + W
    ys = [f"y_{i}" for i in range(n)]
    qs = [[f"q_{i}_{j}" for j in range(k)] for i in range(n)]
    qflat = [qs[i][j] for i in range(n) for j in range(k)]
    colmap = {c: i for i, c in enumerate(cols)}
    mgs = []
    for j in range(k):
        for i in range(j):
            dot = " + ".join(f"{qs[m][i]} * {qs[m][j]}" for m in range(n))
            mgs.append(f"rr = {dot}")
            for m in range(n):
                mgs.append(f"{qs[m][j]} = {qs[m][j]} - rr * {qs[m][i]}")
        nrm = " + ".join(f"{qs[m][j]} * {qs[m][j]}" for m in range(n))
        mgs.append(f"rn = math.sqrt({nrm})")
        mgs.append(f"S[{OLG + j * W} + l] = vlog(rn)")
        for m in range(n):
            mgs.append(f"{qs[m][j]} = {qs[m][j]} / rn")
    Yl = [f"S[{OY + i * W} + l]" for i in range(n)]
    fin = " and ".join(f"np.isfinite({y})" for y in Yl)
    logs_fin = " and ".join(f"np.isfinite(S[{OLG + j * W} + l])" for j in range(k))
    vabs = f"max({', '.join(f'abs({y})' for y in Yl)})" if n > 1 else f"abs({Yl[0]})"
    norm_sq = " + ".join(f"({y} * {y} if {i} < norm_dims else 0.0)" for i, y in enumerate(Yl))
    load_y = [f"{y} = S[{OY + i * W} + l]" for i, y in enumerate(ys)]
    store_y = [f"S[{OY + i * W} + l] = {y}" for i, y in enumerate(ys)]
    load_q = [f"{q} = S[{OQ + i * W} + l]" for i, q in enumerate(qflat)]
    store_q = [f"S[{OQ + i * W} + l] = {q}" for i, q in enumerate(qflat)]
    suffix = "64" if np.dtype(dtype) == np.float64 else "32"
    field_used = cg.used_names(field_code)
    # Each slot's time at step j, for a field that reads t (an autonomous one skips the loop).
    set_t = ["for l in range(W):", f"    S[{OT} + l] = t0 + F(sl[l] + j) * dt"]
    return template("lanes.py.tmpl").format(
        version=TEMPLATE_VERSION, vm_hash=_file_hash(_vecmath), lanes_hash=_file_hash(_lanes),
        vm_imports=", ".join(f"{fn}{suffix} as v{fn}" for fn in ("sin", "cos", "tanh", "exp", "log")),
        dtype=dtype, n=n, k=k, nk=n * k, W=W, ncols=max(len(cols), 1),
        load_p=_indent([f"{p} = P[lane, {i}]" for i, p in enumerate(p_names)], 4),
        prelude=_indent(prelude, 4),
        cols=", ".join(cols or ["dt"]),
        store_c=_indent([f"S[{OC + i * W} + l] = c[{i}]" for i in range(len(cols))], 4),
        set_t_state=_indent(set_t if "t" in cg.used_names(state_code) else [], 16),
        set_t_tan=_indent(set_t if "t" in cg.used_names(tan_code) else [], 12),
        state_step=_lane_block(state_code, load_y, store_y, colmap, 20, W, OC, OT),
        tan_step=_lane_block(tan_code, load_y + load_q, store_y + store_q, colmap, 16, W, OC, OT),
        mgs_step=_indent(load_q + mgs + store_q, 12),
        field_load=_indent([ln for ln in load_y if ln.split(" = ")[0] in field_used]
                           + [f"{c} = S[{OC + i * W} + l]" for c, i in colmap.items() if c in field_used], 4),
        field_code=_indent(field_code, 4),
        all_finite=fin, logs_finite=logs_fin, vabs=vabs, norm_sq=norm_sq,
        NONFINITE=int(Status.NONFINITE), ESCAPED=int(Status.ESCAPED),
        EXIT_SINK=EXIT_SINK, EXIT_UNBOUNDED=EXIT_UNBOUNDED,
        OY=OY, OQ=OQ, OC=OC, OLG=OLG, OGY=OGY, OT=OT, size=size,
    )


def run(f: Callable, spec, y0: np.ndarray, args, in_axes, *, k: int, t0: float = 0.0, dtype: str = "float64",
        sink_exit: bool = False, unbounded_exit: bool = False, threads: int | None = None) -> dict[str, np.ndarray]:
    """Run the compiled kernel on a batch ``y0`` (L, n); raw per-lane arrays (see ``_engine`` for the result)."""
    from .._tangent import initial_tangents

    y0 = np.ascontiguousarray(np.asarray(y0, dtype=dtype))
    L, n = y0.shape
    kern, lane_ids, autonomous = build(f, n, k, dtype, args, in_axes)
    leaves, _, axes = flatten_args(args, in_axes)
    P = lane_params(leaves, axes, lane_ids, L, dtype)
    nb, rpb, spr = spec.n_blocks, spec.renorms_per_block, spec.steps_per_renorm
    out = {
        "y": np.empty((L, n), dtype), "blogs": np.zeros((L, nb, k), dtype), "bnorm": np.full((L, nb), np.nan, dtype),
        "status": np.zeros(L, np.int32), "vmax": np.zeros(L, dtype), "exit": np.zeros(L, np.int8),
        "nblocks": np.zeros(L, np.int64), "t_end": np.zeros(L, dtype),
        "bmean": np.full((L, nb, n), np.nan, dtype), "babs": np.full((L, nb, n), np.nan, dtype),
    }
    F = np.dtype(dtype).type
    norm_dims = n if spec.norm_dims is None else int(spec.norm_dims)
    Q0 = np.ascontiguousarray(initial_tangents(n, k, dtype))
    argv = (lane_width(dtype), y0, P, Q0, F(t0), F(spec.dt), spec.transient_steps, spr, spr, rpb, nb, float(spec.max_norm), norm_dims,
            SINK_TOL, bool(sink_exit and autonomous), bool(unbounded_exit), max(nb // 2, 3),
            EARLY_Z_SIGMA, EARLY_DOMINANCE, EARLY_LATE_SLOPE,
            out["y"], out["blogs"], out["bnorm"], out["status"], out["vmax"], out["exit"], out["nblocks"],
            out["t_end"], out["bmean"], out["babs"])
    threads = threads or default_threads()
    _parallel(kern, block_sizes(L, threads, lane_width(dtype)), threads, argv)
    out["autonomous"] = autonomous
    return out




def default_threads() -> int:
    """Worker threads: one per core this process may run on (HELIJAX_THREADS overrides)."""
    env = os.environ.get("HELIJAX_THREADS")
    if env:
        return max(1, int(env))
    return cpu_cores()


def block_sizes(L: int, threads: int, W: int) -> list[int]:
    """How :func:`_parallel` splits L lanes into the kernel calls the threads take in turn (guided scheduling).

    Within a call the W slots are refilled as lanes stop, so only a call's end
    (its queue empty, slots idling until their last lanes stop) costs slots;
    few, large calls keep that rare. A call takes half the remaining lanes'
    share of a thread, so the last calls are small and the threads finish
    together: at least 4 W lanes (a few slot refills' worth), or an equal
    share per thread where L is small (a refinement rerun of a few lanes
    still uses every thread).
    """
    least = max(1, min(4 * W, -(-L // threads)))
    sizes, left = [], L
    while left > 0:
        b = min(left, max(least, -(-left // (2 * threads))))
        sizes.append(b)
        left -= b
    return sizes


#: Wall seconds this process has spent in the lane kernels (:func:`_parallel`): the share of a job's time
#: that the SIMD probe's rate predicts (``helijax reproduce``'s estimate, ``_report.jobs``).
_kernel_wall = [0.0]


def kernel_seconds() -> float:
    """Wall seconds spent so far in this process's native lane kernels (Lyapunov, window, variational flow)."""
    return _kernel_wall[0]


#: The lane kernels this process has called for the first time, by whether numba compiled them or loaded them
#: from its disk cache: whether this machine's caches are warm (``helijax reproduce``'s estimate: a cold run
#: also pays the compiles).
_first_calls = {"compiled": 0, "loaded": 0}


def first_calls() -> dict[str, int]:
    """How many lane kernels this process compiled, and how many it loaded from the disk cache."""
    return dict(_first_calls)


def _parallel(kern, sizes: list[int], threads: int, argv) -> None:
    """Run consecutive blocks of ``sizes`` lanes on ``threads`` threads that each take the next one (dynamic).

    A block is one kernel call ``kern(lo, hi, *argv)``; it returns when all its
    lanes have stopped, and the thread takes the next block.
    """
    first = 0
    if sizes and getattr(kern, "signatures", None) == []:
        # Its first call compiles (or loads from the disk cache) on one thread, under numba's compiler lock:
        # not kernel time. Its first block runs then, alone, outside the count.
        kern(0, sizes[0], *argv)
        first, sizes = sizes[0], sizes[1:]
        stats = getattr(kern, "stats", None)
        if stats is not None:
            _first_calls["loaded" if sum(stats.cache_hits.values()) else "compiled"] += 1
    t0 = time.perf_counter()
    try:
        _run_blocks(kern, sizes, threads, argv, first)
    finally:
        _kernel_wall[0] += time.perf_counter() - t0


def _run_blocks(kern, sizes: list[int], threads: int, argv, first: int = 0) -> None:
    bounds = (first + np.concatenate([[0], np.cumsum(sizes)])).astype(int).tolist()
    threads = max(1, min(threads, len(bounds) - 1))
    nxt = iter(range(len(bounds) - 1))
    lock = threading.Lock()
    errors: list[BaseException] = []

    def work():
        try:
            while True:
                with lock:
                    i = next(nxt, None)
                if i is None or errors:
                    return
                kern(bounds[i], bounds[i + 1], *argv)
        except BaseException as exc:  # re-raised in the caller
            errors.append(exc)

    if threads == 1:
        work()
    else:
        pool = [threading.Thread(target=work, daemon=True) for _ in range(threads)]
        for th in pool:
            th.start()
        for th in pool:
            th.join()
    if errors:
        raise errors[0]
