"""The native CPU backend: Benettin's algorithm as one compiled loop per lane.

XLA:CPU evaluates a vmapped RK4 step as a dozen separate loops over the batch,
each re-reading the state and recomputing shared subexpressions; a point-step
then costs several hundred ns. Here JAX still derives everything (the RK4
step of ``f`` and of its tangent system from ``jax.linearize``), but the
resulting jaxpr is transcribed to scalar code (:mod:`._codegen`) and compiled
by numba with the whole run of one lane (transient, tangent steps, QR,
block statistics, early exits) in registers. Lanes run in parallel threads
(``prange``), independently, so a lane's result never depends on the batch
it ran in, and a lane that finishes early frees its thread for the next.

The numerics follow :func:`._lyapunov._benettin`: same steps, same time
formula, same block statistics; QR is modified Gram-Schmidt (``|R_jj|`` equal
to Householder's up to rounding). Compiled kernels are cached on disk.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from . import _codegen as cg
from ._status import Status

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
    leaves, tree, axes = flatten_args(args, in_axes)
    # Every leaf is a per-lane input except unswept Python zeros: a literal
    # zero lets the field drop what it multiplies (the open loop skips the
    # tanh feedback and its time dependence). So one kernel serves every
    # parameter set with the same zeros, compiled once and cached on disk, and
    # a point alone runs the very code (and bits) it runs inside a sweep.
    lane_ids = [i for i, (x, a) in enumerate(zip(leaves, axes))
                if a is not None or not isinstance(x, (int, float, np.integer, np.floating)) or x != 0]
    baked = tuple((type(leaves[i]).__name__, float(leaves[i])) if i not in lane_ids
                  else ("lane", np.shape(leaves[i])[1:] if axes[i] is not None else np.shape(leaves[i]))
                  for i in range(len(leaves)))
    key = (f, n, k, dtype, tree, baked)
    with _lock:
        hit = _built.get(key)
    if hit is None:
        hit = _build(f, n, k, dtype, leaves, tree, axes, lane_ids)
        with _lock:
            _built[key] = hit
    return hit


_built: dict[Any, tuple[Any, list[int], bool]] = {}


def _build(f, n, k, dtype, leaves, tree, axes, lane_ids):
    import jax
    import jax.numpy as jnp

    from ._lyapunov import rk4_step, tangent_field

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
    g = tangent_field(f)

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

    em = cg.Emitter()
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

    def block(jp, ins):
        body = em.new_block()
        outs = cg.transcribe(em, jp.jaxpr, jp.consts, ins)
        return body, outs

    b_state, o_state = block(j_state, [t_sym, dt_sym, y_in, *p_arrays])
    state_code = b_state + [_tuple_assign(y_in.ravel(), o_state[0].ravel())]
    b_tan, o_tan = block(j_tan, [t_sym, dt_sym, y_in, q_in, *p_arrays])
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


_TEMPLATE = '''\
# Generated by helijax._native from the jaxpr of a vector field; do not edit.
import math
import numpy as np
import numba

F = np.{dtype}


@numba.njit(cache=True, nogil=True, inline="always")
def status_of(finite, vabs, max_norm):
    # As _lyapunov._benettin: non-finite first, then the escape bound.
    if not finite:
        return {NONFINITE}
    if vabs > max_norm:
        return {ESCAPED}
    return 0


# The parameter-only values, once per lane, without FMA contraction: derived
# parameters (Q_m = C_m T_m^1.5 + D_m, ...) round as plain IEEE arithmetic.
@numba.njit(cache=True, nogil=True, error_model="numpy")
def prelude(dt, P, lane):
{load_p}
{prelude}
        return ({prelude_out},)


# fastmath "contract" lets LLVM fuse a*b+c into an FMA (25-30 % faster here) and
# nothing else: NaN/inf semantics and the order of operations stay IEEE. Every
# lane runs this same code, so results still do not depend on the batch.
@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath={{"contract"}})
def one_lane(lane, Y0, P, Q0, t0, dt, n_tr, n_check, spr, rpb, nb, max_norm, norm_dims, sink_tol, sink_exit,
             unb_exit, unb_min, unb_sigma, unb_dom, unb_late, out_y, out_blogs, out_bnorm, out_status,
             out_vmax, out_exit, out_nblocks, out_t):
    if True:
{load_y}
        {prelude_out}, = prelude(dt, P, lane)
        status = 0
        ext = 0
        nblk = 0
        g_y = np.empty({n}, dtype=F)
{save_good}
        # Transient: state only, checked every n_check steps.
        s = 0
        while s < n_tr:
            m = min(n_check, n_tr - s)
            for j in range(m):
                t = t0 + F(s + j) * dt
{state_code}
            s += m
            vabs = {vabs}
            status = status_of({all_finite}, vabs, max_norm)
            if status != 0:
{restore_good}
                break
{save_good_in}
            if sink_exit:
                t = t0 + F(s) * dt
{field_code}
                if fmax <= sink_tol * (1.0 + vabs):
                    ext = {EXIT_SINK}
                    break
        it = s
        vmax = {vabs}
        if status == 0 and ext == 0:
{load_q}
            for b in range(nb):
{zero_acc}
                nsum = 0.0
                failed = False
                for r in range(rpb):
{save_good_r}
                    for j in range(spr):
                        t = t0 + F(it + j) * dt
{tan_code}
                    it += spr
{mgs}
                    vabs = {vabs}
                    status = status_of({all_finite} and {logs_finite}, vabs, max_norm)
                    if status != 0:
{restore_good_r}
                        failed = True
                        break
                    if vabs > vmax:
                        vmax = vabs
{acc_logs}
                    nsum += math.sqrt({norm_sq})
{store_blogs}
                out_bnorm[lane, b] = np.nan if failed else nsum / rpb
                nblk = b + 1
                if failed:
                    break
                if sink_exit:
                    t = t0 + F(it) * dt
{field_code_b}
                    if fmax <= sink_tol * (1.0 + vabs):
                        ext = {EXIT_SINK}
                        break
                if unb_exit and nblk >= unb_min:
                    # Least-squares trend of the block norms so far (as _regimes.growth).
                    mt = 0.0
                    my = 0.0
                    for i in range(nblk):
                        mt += i + 0.5
                        my += out_bnorm[lane, i]
                    mt /= nblk
                    my /= nblk
                    sxx = 0.0
                    sxy = 0.0
                    for i in range(nblk):
                        sxx += (i + 0.5 - mt) ** 2
                        sxy += (i + 0.5 - mt) * (out_bnorm[lane, i] - my)
                    slope = sxy / sxx
                    ss = 0.0
                    for i in range(nblk):
                        e = out_bnorm[lane, i] - (my + slope * (i + 0.5 - mt))
                        ss += e * e
                    scatter = math.sqrt(ss / max(nblk - 2, 1))
                    se = scatter / math.sqrt(sxx)
                    # Dominance against the scatter about a parabola (as _regimes.curved_scatter).
                    mu = 0.0
                    for i in range(nblk):
                        mu += (i + 0.5 - mt) ** 2
                    mu /= nblk
                    pu = 0.0
                    for i in range(nblk):
                        pu += ((i + 0.5 - mt) ** 2 - mu) * (i + 0.5 - mt)
                    pu /= sxx
                    uu = 0.0
                    ru = 0.0
                    for i in range(nblk):
                        u = (i + 0.5 - mt) ** 2 - mu - pu * (i + 0.5 - mt)
                        e = out_bnorm[lane, i] - (my + slope * (i + 0.5 - mt))
                        uu += u * u
                        ru += e * u
                    c2 = ru / uu if uu > 0 else 0.0
                    sq = 0.0
                    for i in range(nblk):
                        u = (i + 0.5 - mt) ** 2 - mu - pu * (i + 0.5 - mt)
                        e = out_bnorm[lane, i] - (my + slope * (i + 0.5 - mt)) - c2 * u
                        sq += e * e
                    qscatter = math.sqrt(sq / max(nblk - 3, 1))
                    h = nblk // 2
                    lt = 0.0
                    ly = 0.0
                    for i in range(h, nblk):
                        lt += i + 0.5
                        ly += out_bnorm[lane, i]
                    lt /= nblk - h
                    ly /= nblk - h
                    lxx = 0.0
                    lxy = 0.0
                    for i in range(h, nblk):
                        lxx += (i + 0.5 - lt) ** 2
                        lxy += (i + 0.5 - lt) * (out_bnorm[lane, i] - ly)
                    late = lxy / lxx
                    rise = slope * (nblk - 1)
                    if slope > unb_sigma * se and rise > unb_dom * qscatter and late >= unb_late * slope:
                        ext = {EXIT_UNBOUNDED}
                        break
        out_status[lane] = status
        out_exit[lane] = ext
        out_nblocks[lane] = nblk
        out_vmax[lane] = vmax
        out_t[lane] = t0 + F(it) * dt
{store_y}


@numba.njit(cache=True, nogil=True)
def drive(lo, hi, Y0, P, Q0, t0, dt, n_tr, n_check, spr, rpb, nb, max_norm, norm_dims, sink_tol, sink_exit,
          unb_exit, unb_min, unb_sigma, unb_dom, unb_late, out_y, out_blogs, out_bnorm, out_status,
          out_vmax, out_exit, out_nblocks, out_t):
    for lane in range(lo, hi):
        one_lane(lane, Y0, P, Q0, t0, dt, n_tr, n_check, spr, rpb, nb, max_norm, norm_dims, sink_tol, sink_exit,
                 unb_exit, unb_min, unb_sigma, unb_dom, unb_late, out_y, out_blogs, out_bnorm, out_status,
                 out_vmax, out_exit, out_nblocks, out_t)
'''


def _driver_source(n, k, dtype, p_names, prelude, state_code, tan_code, field_code) -> str:
    ys = [f"y_{i}" for i in range(n)]
    qs = [[f"q_{i}_{j}" for j in range(k)] for i in range(n)]
    i8, i12, i16, i20, i24 = 8, 12, 16, 20, 24
    mgs = []
    for j in range(k):
        for i in range(j):
            dot = " + ".join(f"{qs[m][i]} * {qs[m][j]}" for m in range(n))
            mgs.append(f"rr = {dot}")
            for m in range(n):
                mgs.append(f"{qs[m][j]} = {qs[m][j]} - rr * {qs[m][i]}")
        nrm = " + ".join(f"{qs[m][j]} * {qs[m][j]}" for m in range(n))
        mgs.append(f"rn = math.sqrt({nrm})")
        mgs.append(f"lg_{j} = np.log(rn)")
        for m in range(n):
            mgs.append(f"{qs[m][j]} = {qs[m][j]} / rn")
    fin = " and ".join(f"np.isfinite({y})" for y in ys)
    logs_fin = " and ".join(f"np.isfinite(lg_{j})" for j in range(k))
    vabs = f"max({', '.join(f'abs({y})' for y in ys)})" if n > 1 else f"abs({ys[0]})"
    norm_sq = " + ".join(f"({ys[i]} * {ys[i]} if {i} < norm_dims else 0.0)" for i in range(n))
    return _TEMPLATE.format(
        dtype=dtype, n=n,
        load_y=_indent([f"{y} = Y0[lane, {i}]" for i, y in enumerate(ys)], i8),
        load_p=_indent([f"{p} = P[lane, {i}]" for i, p in enumerate(p_names)], i8),
        prelude=_indent(prelude, i8),
        prelude_out=", ".join(list(p_names) + [ln.split(" = ", 1)[0] for ln in prelude] or ["dt"]),
        save_good=_indent([f"g_y[{i}] = {y}" for i, y in enumerate(ys)], i8),
        save_good_r=_indent([f"g_y[{i}] = {y}" for i, y in enumerate(ys)], i20),
        save_good_in=_indent([f"g_y[{i}] = {y}" for i, y in enumerate(ys)], i12),
        restore_good=_indent([f"{y} = g_y[{i}]" for i, y in enumerate(ys)], i16),
        restore_good_r=_indent([f"{y} = g_y[{i}]" for i, y in enumerate(ys)], i24),
        state_code=_indent(state_code, i16),
        field_code=_indent(field_code, i16),
        field_code_b=_indent(field_code, i20),
        all_finite=fin, logs_finite=logs_fin, vabs=vabs, norm_sq=norm_sq,
        load_q=_indent([f"{qs[i][j]} = Q0[{i}, {j}]" for i in range(n) for j in range(k)], i12),
        zero_acc=_indent([f"acc_{j} = 0.0" for j in range(k)], i16),
        tan_code=_indent(tan_code, i24),
        mgs=_indent(mgs, i20),
        acc_logs=_indent([f"acc_{j} += lg_{j}" for j in range(k)], i20),
        store_blogs=_indent([f"out_blogs[lane, b, {j}] = acc_{j}" for j in range(k)], i16),
        store_y=_indent([f"out_y[lane, {i}] = {y}" for i, y in enumerate(ys)], i8),
        NONFINITE=int(Status.NONFINITE), ESCAPED=int(Status.ESCAPED),
        EXIT_SINK=EXIT_SINK, EXIT_UNBOUNDED=EXIT_UNBOUNDED,
    ).replace("@@", "")


def run(f: Callable, spec, y0: np.ndarray, args, in_axes, *, k: int, t0: float = 0.0, dtype: str = "float64",
        sink_exit: bool = False, unbounded_exit: bool = False, threads: int | None = None) -> dict[str, np.ndarray]:
    """Run the compiled kernel on a batch ``y0`` (L, n); raw per-lane arrays (see ``_engine`` for the result)."""
    from ._lyapunov import initial_tangents
    from ._regimes import DOMINANCE, Z_SIGMA

    y0 = np.ascontiguousarray(np.asarray(y0, dtype=dtype))
    L, n = y0.shape
    kern, lane_ids, autonomous = build(f, n, k, dtype, args, in_axes)
    leaves, _, axes = flatten_args(args, in_axes)
    cols = []
    for i in lane_ids:
        x = np.asarray(leaves[i], dtype=dtype)
        cols.append(x.reshape(L, -1) if axes[i] is not None else np.broadcast_to(x.ravel(), (L, x.size)))
    P = np.ascontiguousarray(np.concatenate(cols, axis=1) if cols else np.zeros((L, 0), dtype))
    nb, rpb, spr = spec.n_blocks, spec.renorms_per_block, spec.steps_per_renorm
    out = {
        "y": np.empty((L, n), dtype), "blogs": np.zeros((L, nb, k), dtype), "bnorm": np.full((L, nb), np.nan, dtype),
        "status": np.zeros(L, np.int32), "vmax": np.zeros(L, dtype), "exit": np.zeros(L, np.int8),
        "nblocks": np.zeros(L, np.int64), "t_end": np.zeros(L, dtype),
    }
    F = np.dtype(dtype).type
    norm_dims = n if spec.norm_dims is None else int(spec.norm_dims)
    Q0 = np.ascontiguousarray(initial_tangents(n, k, dtype))
    argv = (y0, P, Q0, F(t0), F(spec.dt), spec.transient_steps, spr, spr, rpb, nb, float(spec.max_norm), norm_dims,
            SINK_TOL, bool(sink_exit and autonomous), bool(unbounded_exit), max(nb // 2, 3),
            2 * Z_SIGMA, 2 * DOMINANCE, 0.75,
            out["y"], out["blogs"], out["bnorm"], out["status"], out["vmax"], out["exit"], out["nblocks"],
            out["t_end"])
    _parallel(kern, L, threads or default_threads(), argv)
    out["autonomous"] = autonomous
    return out


#: A lane stops as converged when max |f(y)| <= SINK_TOL (1 + |y|): then |y - y*|
#: is ~ SINK_TOL / |slowest eigenvalue|, far inside any basin of a hyperbolic sink.
SINK_TOL = 1e-10


def default_threads() -> int:
    """Worker threads: one per core this process may run on (HELIJAX_THREADS overrides)."""
    env = os.environ.get("HELIJAX_THREADS")
    if env:
        return max(1, int(env))
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


#: Lanes a thread takes at a time. Small, so lanes that stop early (sinks,
#: run-aways, blow-ups) free their thread for the rest: the batch costs what
#: its unfinished lanes cost, with no repacking.
CHUNK = 2


def _parallel(kern, L: int, threads: int, argv) -> None:
    """Run lanes [0, L) on ``threads`` threads that each take the next CHUNK lanes (dynamic scheduling)."""
    import itertools

    threads = max(1, min(threads, -(-L // CHUNK)))
    counter = itertools.count(0, CHUNK)
    lock = threading.Lock()
    errors: list[BaseException] = []

    def work():
        try:
            while True:
                with lock:
                    lo = next(counter)
                if lo >= L or errors:
                    return
                kern(lo, min(lo + CHUNK, L), *argv)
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
