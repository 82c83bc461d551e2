"""The cycle continuations' shooting system on the native variational flow (:mod:`helijax._native.flow`), on the CPU.

:func:`.cycle_branches.continue_cycle` and :func:`.cycle_curves.continue_cycle_curve` solve, point after point,
the single-shooting system of :mod:`.shooting` with free parameters. In XLA every Newton step differentiates
the RK4 loop with ``jax.jacfwd`` (the curves: ``jacfwd`` of ``jacfwd``, since their extended systems hold the
monodromy), and that loop, with its compiles, was most of the cost: 93 of the 145 s of the report's cycle
curves (``helijax reproduce --full``, 2-core EPYC).

Here one native call runs the lanes of one Newton evaluation: the point itself, whose lane gives the period
map, the monodromy and d/dT exactly (to rounding, as XLA's first derivatives), and the point moved by
``+-h`` along each unknown whose derivative is not exact: the parameters (each a lane input, so the kernel is
the Floquet output's, compiled once per field and cached on disk), and for the curves the states and the
period too, since their extended systems need the monodromy's derivatives. Those are central differences,
about 1e-10 relative. The error enters only the Newton matrix, not the residual: Newton converges to the same
root (the residual's own tolerance), linearly at a rate of about that error.

Single shooting only (``segments == 1``); multiple shooting, GPUs and fields the transcription does not cover
use XLA (``backend="auto"`` falls back with a warning, an explicit ``"native"`` gets a one-line
:class:`.shooting.CycleError`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .continuation import _set
from .shooting import CycleError, Shooting, host_scalars, native_unavailable, native_unsupported, native_wanted

#: The relative step of the central differences (the cube root of the float64 epsilon: truncation and
#: rounding errors of the same size, about 1e-10 relative).
FD_STEP = 6e-6


_layouts: dict[Any, tuple[Any, list, Any, list[int]]] = {}


def _lane_args(args, flds: tuple[str, ...], P: np.ndarray):
    """``(args, in_axes)`` with each of ``flds`` a lane array (the columns of ``P``), and the other scalar float
    leaves as Python floats: the Floquet output's parameters look so (:func:`.floquet.floquet_outputs` from a
    sweep's points), so these lanes run the kernel it compiled, loaded from the disk cache (a zero is baked in).

    The layout (which leaves the fields are) is found once per ``args`` object: ``eqx.tree_at`` costs about a
    millisecond a field, and a curve evaluates its lanes thousands of times."""
    import jax

    key = (id(args), tuple(flds))
    hit = _layouts.get(key)
    if hit is None or hit[0] is not args:
        leaves, tree = jax.tree_util.tree_flatten(host_scalars(args))
        marks = [object() for _ in flds]
        marked = args
        for fl, mk in zip(flds, marks):
            marked = _set(marked, fl, mk)
        flat = jax.tree_util.tree_leaves(marked, is_leaf=lambda x: any(x is mk for mk in marks))
        pos = [next(i for i, x in enumerate(flat) if x is mk) for mk in marks]
        if len(_layouts) > 64:  # one entry per continuation's args: keep a few
            _layouts.clear()
        hit = _layouts[key] = (args, leaves, tree, pos)
    _, leaves, tree, pos = hit
    leaves, axes = list(leaves), [None] * len(leaves)
    for i, j in enumerate(pos):
        leaves[j], axes[j] = np.ascontiguousarray(P[:, i], dtype=float), 0
    return jax.tree_util.tree_unflatten(tree, leaves), jax.tree_util.tree_unflatten(tree, axes)


def flows(f: Callable, t: float, flds: tuple[str, ...], args, X: np.ndarray, T: np.ndarray, P: np.ndarray,
          steps: int):
    """Per lane, ``steps`` RK4 steps over ``T`` from ``X`` at parameters ``P``: ``(Y, dY/dX, dY/dT)``.

    ``X`` (L, n), ``T`` (L,), ``P`` (L, len(flds)); returns arrays (L, n), (L, n, n), (L, n)."""
    from .._native.flow import variational_flow

    X, P = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(P, float))
    a, ax = _lane_args(args, flds, P)
    with np.errstate(all="ignore"):
        return variational_flow(f, X, np.asarray(T, float).reshape(-1), a, ax, t=float(t), steps=int(steps))


def check_backend_name(backend: str) -> None:
    """A one-line :class:`CycleError` for a backend name that is none of ``auto``, ``native``, ``xla``."""
    from .._engine import BACKENDS

    if backend not in BACKENDS:
        raise CycleError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")


def use_native(backend: str, spec: Shooting, f: Callable, t: float, flds: tuple[str, ...], args, x: np.ndarray,
               T: float, p: np.ndarray) -> bool:
    """Whether the continuation's corrector runs natively: ``backend`` resolved to native, single shooting, and
    the field transcribable (tried here on one lane; ``auto`` falls back to XLA with a warning where it is not,
    an explicit ``native`` raises a one-line :class:`CycleError`)."""
    if not native_wanted(backend, spec):
        return False
    try:
        flows(f, t, flds, args, np.asarray(x, float)[None], np.array([T]), np.asarray(p, float)[None], spec.steps)
    except native_unsupported() as exc:
        native_unavailable(backend, exc, stacklevel=3)
        return False
    return True


def _perturbed(u: np.ndarray, h: np.ndarray, dirs) -> tuple[np.ndarray, np.ndarray]:
    """Lanes ``u``, then ``u + h_j e_j`` and ``u - h_j e_j`` for each ``j`` of ``dirs``; the steps as represented."""
    U = np.repeat(u[None], 1 + 2 * len(dirs), axis=0)
    for i, j in enumerate(dirs):
        U[1 + 2 * i, j] += h[j]
        U[2 + 2 * i, j] -= h[j]
    return U, np.array([U[1 + 2 * i, j] - U[2 + 2 * i, j] for i, j in enumerate(dirs)])


def _steps(x, T, p, pscale):
    u = np.concatenate([x, [T], p])
    h = FD_STEP * np.maximum(1.0, np.abs(u))
    # A parameter's own scale (its value, or its continuation step's scale), not 1; 1 where both are 0.
    ps = np.maximum(np.abs(p), np.abs(pscale))
    h[len(x) + 1:] = FD_STEP * np.where(ps > 0, ps, 1.0)
    return u, h


def _assemble(x, Y, Jx, JT, Jp, x_ref, f_ref):
    n = len(x)
    G = np.concatenate([Y - x, [np.dot(f_ref, x - x_ref)]])
    A = np.zeros((n + 1, n + 1 + Jp.shape[1]))
    A[:n, :n] = Jx - np.eye(n)
    A[:n, n] = JT
    A[:n, n + 1:] = Jp
    A[n, :n] = f_ref
    return G, A, Jx


def shooting(f, t, flds, args, x, T, p, pscale, x_ref, f_ref, steps):
    """Single shooting at one point: ``(G, A, M)`` as :func:`.shooting._system` gives them (``A`` with one column
    per parameter after d/dT, per unit of p: central differences of the period map, the rest exact; ``pscale``
    the parameters' continuation scale, which sets the differences' step where a parameter is 0)."""
    n, k = len(x), len(p)
    u, h = _steps(x, T, p, np.asarray(pscale, float))
    U, d = _perturbed(u, h, range(n + 1, n + 1 + k))
    Y, Jx, JT = flows(f, t, flds, args, U[:, :n], U[:, n], U[:, n + 1:], steps)
    Jp = ((Y[1::2] - Y[2::2]) / d[:, None]).T
    return _assemble(x, Y[0], Jx[0], JT[0], Jp, x_ref, f_ref)


def shooting_with_derivatives(f, t, flds, args, x, T, p, pscale, x_ref, f_ref, steps):
    """:func:`shooting` and the derivatives of the monodromy ``M`` and of ``dY/dT`` along each of the ``n + 1 + k``
    unknowns ``(x, T, q)``, ``p = p0 + pscale q``: central differences, all in one native call.

    Returns ``(G, A, M, dM (n + 1 + k, n, n), dJT (n + 1 + k, n))``; ``A``'s parameter columns are per unit of q."""
    n = len(x)
    u, h = _steps(x, T, p, pscale)
    U, d = _perturbed(u, h, range(len(u)))
    Y, Jx, JT = flows(f, t, flds, args, U[:, :n], U[:, n], U[:, n + 1:], steps)
    Jp = ((Y[2 * n + 3::2] - Y[2 * n + 4::2]) / d[n + 1:, None]).T
    G, A, M = _assemble(x, Y[0], Jx[0], JT[0], Jp * pscale, x_ref, f_ref)
    dM = (Jx[1::2] - Jx[2::2]) / d[:, None, None]
    dJT = (JT[1::2] - JT[2::2]) / d[:, None]
    scale = np.concatenate([np.ones(n + 1), pscale])  # d/dq = pscale d/dp
    return G, A, M, dM * scale[:, None, None], dJT * scale[:, None]


def newton(evaluate: Callable, z0: np.ndarray, max_iter: int, converged: Callable):
    """Newton on a square system, on the host: ``evaluate(z) -> (H, B, payload)``, ``z <- z - B^-1 H`` until
    ``converged(H1, z1, dz)`` or a non-finite step, at most ``max_iter`` steps (the XLA correctors' loop).

    Returns ``(z, H, payload, iterations)``; a singular ``B`` gives a non-finite step (as XLA's LU), which stops."""
    z = np.asarray(z0, float)
    H, B, payload = evaluate(z)
    k = 0
    while k < max_iter:
        try:
            dz = np.linalg.solve(B, -H)
        except np.linalg.LinAlgError:
            dz = np.full_like(H, np.nan)
        z = z + dz
        H, B, payload = evaluate(z)
        k += 1
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(dz))) or converged(H, z, dz):
            break
    return z, H, payload, k
