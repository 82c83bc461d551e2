"""The cycle continuations' shooting system on the native variational flow (:mod:`helijax._native.flow`), on the CPU.

:func:`.cycle_branches.continue_cycle` and :func:`.cycle_curves.continue_cycle_curve` solve, point after point,
the single-shooting system of :mod:`.shooting` with free parameters. In XLA every Newton step differentiates
the RK4 loop with ``jax.jacfwd`` (the curves: ``jacfwd`` of ``jacfwd``, since their extended systems hold the
monodromy), and that loop was most of the cost: 93 of the 145 s of the report's cycle curves
(``helijax reproduce --full``, 2-core EPYC).

Here the parameters become states. The field ``g(t, (y, p)) = (f(t, y, args(p)), 0)`` has the flow
``(phi_T(y; p), p)``, so one lane of the native variational flow of ``g`` gives the period map, its Jacobian
in ``y`` (the monodromy), in ``T`` and in ``p``, exactly as XLA's first derivatives (to rounding). The curves'
second derivatives (of the monodromy, and of the shooting Jacobian for a fold) are central differences of
those first derivatives along each unknown, one lane per side: ``2 (n + 3)`` more lanes of the same call. Their
error (about 1e-10 relative) enters only the Newton matrix, not the residual: Newton then converges to the
same root (the residual's own tolerance), linearly at a rate of about that error.

Single shooting only (``segments == 1``); multiple shooting, GPUs and fields the transcription does not cover
use XLA (``backend="auto"`` falls back with a warning, an explicit ``"native"`` gets a one-line
:class:`.shooting.CycleError`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import jax.numpy as jnp
import numpy as np

from .continuation import _set
from .shooting import CycleError, Shooting

_wrapped: dict[Any, Callable] = {}

#: The relative step of the central differences (the cube root of the float64 epsilon: truncation and
#: rounding errors of the same size, about 1e-10 relative).
FD_STEP = 6e-6


def with_parameters(f: Callable, flds: tuple[str, ...]) -> Callable:
    """``g(t, (y, p), args) = (f(t, y, args with flds = p), 0)``: the parameters as states that do not move.

    One function object per ``(f, flds)``: the native kernel is compiled (and cached) per field object."""
    key = (f, tuple(flds))
    g = _wrapped.get(key)
    if g is None:
        k = len(flds)

        def g(t, w, args):
            n = w.shape[0] - k
            a = args
            for i, fl in enumerate(flds):
                a = _set(a, fl, w[n + i])
            return jnp.concatenate([f(t, w[:n], a), jnp.zeros((k,), w.dtype)])

        _wrapped[key] = g
    return g


def flows(f: Callable, t: float, flds: tuple[str, ...], args, X: np.ndarray, T: np.ndarray, P: np.ndarray,
          steps: int):
    """Per lane, ``steps`` RK4 steps over ``T`` from ``X`` at parameters ``P``: ``(Y, dY/dX, dY/dT, dY/dP)``.

    ``X`` (L, n), ``T`` (L,), ``P`` (L, len(flds)); returns arrays (L, n), (L, n, n), (L, n), (L, n, k)."""
    from .._native.flow import variational_flow

    X, P = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(P, float))
    n = X.shape[1]
    W = np.concatenate([X, P], axis=1)
    with np.errstate(all="ignore"):
        Yw, Jw, JTw = variational_flow(with_parameters(f, flds), W, np.asarray(T, float).reshape(-1), args, None,
                                       t=float(t), steps=int(steps))
    return Yw[:, :n], Jw[:, :n, :n], JTw[:, :n], Jw[:, :n, n:]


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
    from .._engine import resolve_backend
    from .._native.codegen import Unsupported

    if resolve_backend(backend) != "native":
        return False
    if spec.segments != 1:
        if backend == "native":
            raise CycleError("backend 'native' does single shooting; use backend='xla' for segments > 1")
        return False
    try:
        flows(f, t, flds, args, np.asarray(x, float)[None], np.array([T]), np.asarray(p, float)[None], spec.steps)
    except Unsupported as exc:
        if backend == "native":
            raise CycleError(f"backend 'native' cannot compile this field: {exc}") from None
        warnings.warn(f"helijax: native backend unavailable for this field ({exc}); using XLA", stacklevel=3)
        return False
    return True


def shooting(f, t, flds, args, x, T, p, x_ref, f_ref, steps):
    """Single shooting at one point: ``(G, A, M)`` as :func:`.shooting._system` gives them (``A`` with one column
    per parameter after d/dT)."""
    Y, Jx, JT, Jp = (v[0] for v in flows(f, t, flds, args, x[None], np.array([T]), np.asarray(p)[None], steps))
    return _assemble(x, Y, Jx, JT, Jp, x_ref, f_ref)


def _assemble(x, Y, Jx, JT, Jp, x_ref, f_ref):
    n = len(x)
    G = np.concatenate([Y - x, [np.dot(f_ref, x - x_ref)]])
    A = np.zeros((n + 1, n + 1 + Jp.shape[1]))
    A[:n, :n] = Jx - np.eye(n)
    A[:n, n] = JT
    A[:n, n + 1:] = Jp
    A[n, :n] = f_ref
    return G, A, Jx


def shooting_with_derivatives(f, t, flds, args, x, T, p, pscale, x_ref, f_ref, steps):
    """:func:`shooting` and the derivatives of the monodromy ``M`` and of ``dY/dT`` along each of the ``n + 1 + k``
    unknowns ``(x, T, q)``, ``p = p0 + pscale q``: central differences, all in one native call.

    Returns ``(G, A, M, dM (n + 1 + k, n, n), dJT (n + 1 + k, n))``; ``A``'s parameter columns are per unit of q."""
    n, k = len(x), len(p)
    u = np.concatenate([x, [T], p])
    h = FD_STEP * np.maximum(1.0, np.abs(u))
    h[n + 1:] = FD_STEP * np.maximum(np.abs(p), np.abs(pscale))  # a parameter's own scale, not 1
    U = np.repeat(u[None], 1 + 2 * len(u), axis=0)
    for j in range(len(u)):
        U[1 + 2 * j, j] += h[j]
        U[2 + 2 * j, j] -= h[j]
    h = (U[1::2] - U[2::2]).diagonal()  # the steps as represented: (u + h) - (u - h)
    Y, Jx, JT, Jp = flows(f, t, flds, args, U[:, :n], U[:, n], U[:, n + 1:], steps)
    G, A, M = _assemble(x, Y[0], Jx[0], JT[0], Jp[0] * pscale, x_ref, f_ref)
    dM = (Jx[1::2] - Jx[2::2]) / h[:, None, None]
    dJT = (JT[1::2] - JT[2::2]) / h[:, None]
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
