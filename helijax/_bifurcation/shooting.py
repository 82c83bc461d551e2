"""Periodic orbits of any field ``f(t, y, args)``: shooting, Floquet multipliers, continuation, PD/NS/fold of cycles.

A cycle of period ``T`` through ``x`` solves ``phi_T(x) = x``, where
``phi_t`` is the flow of ``dy/dt = f(t0, y, args)`` (an autonomous field,
evaluated at the fixed time ``t0`` like the equilibrium continuation). The
flow is fixed-step RK4 with ``steps`` steps per period, under ``jit``; the
unknowns are the states at the starts of ``segments`` equal segments and
``T`` (single shooting for one segment, multiple shooting for more), and a
Poincaré phase condition ``f(x_ref) . (x_0 - x_ref) = 0`` fixes the point
on the orbit. Newton's method runs on the discretised map itself, its
Jacobian taken by ``jax.jacfwd`` through the RK4 loop (d/dT included), so it
converges quadratically to the cycle of the discrete flow; the period's
error is RK4's, ``O((T / steps)^4)``.

The monodromy matrix ``M = d phi_T / dx`` (the product of the segments'
Jacobians) gives the Floquet multipliers. ``M f(x) = f(x)`` holds on a cycle,
so in the basis ``(f / |f|, Q)`` with ``Q`` an orthonormal basis of ``f``'s
complement, ``M`` is block upper triangular: the nontrivial multipliers are
the eigenvalues of ``Q^T M Q`` (smooth along a branch, whatever the trivial
one does), and the trivial multiplier is the eigenvalue of ``M`` whose
eigenvector is most nearly parallel to ``f``; ``|mu_trivial - 1|`` measures
the accuracy of the monodromy (Kuznetsov, Elements of Applied Bifurcation
Theory, 3rd ed., Sect. 1.5 and Theorem 1.6).

Their continuation and bifurcations: :mod:`.cycle_branches`.
"""

from __future__ import annotations


import dataclasses
import math
import warnings
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Complex, Float, Int, PyTree

from .continuation import (
    ContinuationError,
    _as_arrays,
    _set,
)
from .._lyapunov import traceable
from .._tangent import rk4_step
from .._model import did_you_mean
from .._status import FlagEnum

#: A start is an equilibrium, not a point of a cycle, when max|f(y0)| is below this times (1 + max|y0|).
EQUILIBRIUM_TOL = 1e-8
#: A converged "cycle" whose max|f(x)| * T is below this times (1 + max|x|) has shrunk to an equilibrium.
COLLAPSE_TOL = 1e-6


class CycleError(ContinuationError):
    """Bad input to the cycle finder or the cycle continuation: one line naming the culprit."""


class CycleStatus(FlagEnum):
    """How a lane's cycle search ended."""

    CONVERGED = 0  # Newton converged and the trivial multiplier is within trivial_tol of 1
    NO_RETURN = 1  # the orbit from y0 never came back near y0: no period guess (a state far from any cycle)
    NEWTON_FAILED = 2  # no convergence within max_iter (or a singular Newton matrix)
    PERIOD_RUNAWAY = 3  # the period left [T0 / period_ratio, T0 * period_ratio] (or became <= 0)
    EQUILIBRIUM = 4  # y0 is an equilibrium, or the orbit shrank onto one
    NONFINITE = 5  # the flow or the Newton step became inf/NaN
    INACCURATE = 6  # converged, but the trivial multiplier is farther than trivial_tol from 1: raise steps
    MULTIPLE = 7  # converged to a cycle traversed k > 1 times (the period guess was near k periods)

    @classmethod
    def describe(cls, code: int) -> str:
        return cls(int(code)).name.lower()


class Shooting(eqx.Module):
    """Settings of the shooting cycle finder (a frozen spec).

    Arguments:
        steps: RK4 steps per period (a multiple of ``segments``).
        segments: shooting segments (1: single shooting; more: multiple
            shooting, for cycles whose multipliers are large).
        tol: Newton converges when ``max|phi - x| <= tol * (1 + max|x|)``.
        max_iter: most Newton iterations.
        period_ratio: the period may move by at most this factor from its guess.
        trivial_tol: the largest accepted ``|mu_trivial - 1|``.
        return_dt: the RK4 step of the first-return search (the period guess).
        max_return_time: how long the first-return search integrates.
        return_tol: a crossing of the section counts as the return when its
            distance to y0 is at most this fraction of the orbit's largest
            excursion from y0 so far.
    """

    steps: int = 1000
    segments: int = 1
    tol: float = 1e-10
    max_iter: int = 30
    period_ratio: float = 2.0
    trivial_tol: float = 1e-6
    return_dt: float = 1e-3
    max_return_time: float = 100.0
    return_tol: float = 0.1

    def __check_init__(self):
        for name in ("steps", "segments", "max_iter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) and v >= 1):
                raise CycleError(f"{name} must be a positive integer, got {v!r}")
        if self.steps % self.segments:
            raise CycleError(f"steps ({self.steps}) must be a multiple of segments ({self.segments})")
        for name in ("tol", "trivial_tol", "return_dt", "max_return_time", "return_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise CycleError(f"{name} must be a positive finite number, got {v!r}")
        if not (isinstance(self.period_ratio, (int, float)) and self.period_ratio > 1):
            raise CycleError(f"period_ratio must be a number > 1, got {self.period_ratio!r}")

    @classmethod
    def make(cls, spec: Shooting | None, settings: dict[str, Any]) -> Shooting:
        """``spec``, or the spec the keyword ``settings`` describe (a one-line error for a misspelt one)."""
        names = [f.name for f in dataclasses.fields(cls)]
        for k in settings:
            if k not in names:
                raise CycleError(f"unknown setting {k!r}{did_you_mean(k, names)}")
        if spec is not None and settings:
            raise CycleError("give spec= or keyword settings, not both")
        return spec if spec is not None else cls(**settings)


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------

class Cycle(eqx.Module):
    """A periodic orbit (or the reason there is none); fields may carry a leading lane axis.

    ``multipliers[..., 0]`` is the trivial multiplier (ideally exactly 1);
    ``multipliers[..., 1:]`` are the nontrivial ones by descending modulus.
    ``state`` is the point where the orbit crosses the phase section
    (``f(y0) . (x - y0) = 0``); ``period`` its period. Everything but
    ``status``, ``iterations`` and ``residual`` is NaN unless ``status`` is
    CONVERGED or INACCURATE.

    Attributes:
        state: the orbit's point on the phase section.
        period: its period.
        multipliers: the Floquet multipliers, trivial first, then by descending modulus.
        status: a :class:`CycleStatus` code per lane.
        residual: ``max |phi_T(x) - x|`` over the shooting segments.
        iterations: the Newton steps taken.
        trivial_error: ``|mu_trivial - 1|``, the monodromy's accuracy.
        steps: RK4 steps per period (static).
        segments: shooting segments (static; 1 is single shooting).
    """

    state: Float[Array, "*batch n"]
    period: Float[Array, "*batch"]
    multipliers: Complex[Array, "*batch n"]
    status: Int[Array, "*batch"]  # CycleStatus
    residual: Float[Array, "*batch"]  # max|phi_T(x) - x| over the segments
    iterations: Int[Array, "*batch"]  # Newton steps taken
    trivial_error: Float[Array, "*batch"]  # |mu_trivial - 1|
    steps: int = eqx.field(static=True)
    segments: int = eqx.field(static=True)

    @property
    def converged(self) -> Bool[Array, "*batch"]:
        return np.asarray(self.status) == CycleStatus.CONVERGED

    @property
    def nontrivial(self) -> Complex[Array, "*batch n-1"]:
        return np.asarray(self.multipliers)[..., 1:]

    @property
    def max_multiplier(self) -> Float[Array, "*batch"]:
        """The largest nontrivial |mu| (NaN for a 1-D field or a failed lane)."""
        mu = np.abs(self.nontrivial)
        return mu[..., 0] if mu.shape[-1] else np.full(mu.shape[:-1], np.nan)

    @property
    def angle(self) -> Float[Array, "*batch"]:
        """|arg| of the largest nontrivial multiplier, in [0, pi]: 0 real positive, pi real negative."""
        mu = self.nontrivial
        return np.abs(np.angle(mu[..., 0])) if mu.shape[-1] else np.full(mu.shape[:-1], np.nan)

    @property
    def stable(self) -> Bool[Array, "*batch"]:
        """Every nontrivial |mu| < 1 (an attracting cycle); False for a failed lane."""
        with np.errstate(invalid="ignore"):
            return self.converged & np.all(np.abs(self.nontrivial) < 1.0, axis=-1)

    @property
    def convergence_time(self) -> Float[Array, "*batch"]:
        """``-T / ln|mu_max|``: the e-folding time of the approach to an attracting cycle (inf if |mu_max| >= 1)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            lm = np.log(self.max_multiplier)
            return np.where(lm < 0, -np.asarray(self.period) / lm, np.inf)

    def describe(self) -> dict[str, Any]:
        """Plain Python values of one lane's cycle."""
        return {"status": CycleStatus.describe(self.status), "period": float(self.period),
                "state": np.asarray(self.state).tolist(),
                "multipliers": [[float(m.real), float(m.imag)] for m in np.asarray(self.multipliers)],
                "residual": float(self.residual), "iterations": int(self.iterations),
                "trivial_error": float(self.trivial_error), "steps": self.steps, "segments": self.segments}


# ---------------------------------------------------------------------------
# The discrete flow and the shooting system (jittable, one lane)
# ---------------------------------------------------------------------------

def _flow(f, t, args, x, tau, n):
    """``n`` RK4 steps of length ``tau / n`` from ``x``: the discrete flow over time ``tau``."""
    h = tau / n
    return jax.lax.fori_loop(0, n, lambda i, y: rk4_step(f, t, y, args, h), x)


def _segments(f, t, fld, args, X, T, p, n_seg):
    """The segments' ends and their Jacobians d/d(x_i), d/dT and (with a parameter name) d/dp."""
    m, n = X.shape

    def one(z):
        a = args if fld is None else _set(args, fld, z[n + 1])
        y = _flow(f, t, a, z[:n], z[n] / m, n_seg)
        return y, y

    Z = jnp.concatenate([X, jnp.full((m, 1), T), jnp.full((m, 1), p)], axis=1)
    J, Y = jax.vmap(jax.jacfwd(one, has_aux=True))(Z)
    return Y, J[:, :, :n], J[:, :, n], J[:, :, n + 1]


def _system(f, t, fld, args, X, T, p, x_ref, f_ref, n_seg):
    """The shooting residual ``G = (phi_i - x_{i+1}, phase)`` and its Jacobian in ``(X, T, p)``.

    Returns ``(G, A, M, Y)``: ``A`` is (m n + 1, m n + 2), its last column d/dp.
    """
    m, n = X.shape
    Y, Jx, JT, Jp = _segments(f, t, fld, args, X, T, p, n_seg)
    R = Y - jnp.roll(X, -1, axis=0)
    G = jnp.concatenate([R.reshape(-1), jnp.dot(f_ref, X[0] - x_ref)[None]])
    A = jnp.zeros((m * n + 1, m * n + 2))
    eye = jnp.eye(n)
    for i in range(m):
        j = (i + 1) % m
        A = A.at[i * n:(i + 1) * n, i * n:(i + 1) * n].add(Jx[i])
        A = A.at[i * n:(i + 1) * n, j * n:(j + 1) * n].add(-eye)
    A = A.at[:m * n, m * n].set(JT.reshape(-1))
    A = A.at[:m * n, m * n + 1].set(Jp.reshape(-1))
    A = A.at[m * n, :n].set(f_ref)
    M = Jx[0]
    for i in range(1, m):
        M = Jx[i] @ M
    return G, A, M, Y


def _start_segments(f, t, args, y0, T, m, n_seg):
    """The orbit from ``y0`` sampled at the starts of the ``m`` segments of the guess ``T``."""
    def step(y, _):
        return _flow(f, t, args, y, T / m, n_seg), y
    return jax.lax.scan(step, y0, None, length=m)[1]


def _first_return(f, t, args, y0, dt, n_max, rtol):
    """The first return of the orbit from ``y0`` to the section ``f(y0) . (y - y0) = 0``, near ``y0``.

    An upward crossing counts when its distance to ``y0`` is at most ``rtol``
    times the orbit's largest excursion from ``y0`` so far: far crossings of
    the (global) hyperplane belong to another part of the orbit.
    Returns ``(T, found)``.
    """
    nrm = f(t, y0, args)
    nrm = nrm / jnp.linalg.norm(nrm)

    def cond(c):
        k, _, _, _, found, _, bad = c
        return (k < n_max) & ~found & ~bad

    def body(c):
        k, y, s, R, found, T, bad = c
        y1 = rk4_step(f, t, y, args, dt)
        s1 = jnp.dot(nrm, y1 - y0)
        R = jnp.maximum(R, jnp.max(jnp.abs(y1 - y0)))
        th = s / (s - s1)
        yc = y + th * (y1 - y)
        hit = (s < 0) & (s1 >= 0) & (jnp.max(jnp.abs(yc - y0)) <= rtol * R)
        return (k + 1, y1, s1, R, hit, jnp.where(hit, (k + th) * dt, T), ~jnp.all(jnp.isfinite(y1)))

    z = jnp.zeros((), y0.dtype)
    c = jax.lax.while_loop(cond, body, (jnp.asarray(0), y0, z, z, jnp.asarray(False), z, jnp.asarray(False)))
    return c[5], c[4]


def _newton_lane(f, t, args, y0, T0, spec: Shooting):
    """Newton shooting from ``(y0, T0)`` for one lane (jittable): the raw outputs before the eigenvalues."""
    n = y0.shape[0]
    m = spec.segments
    n_seg = spec.steps // m
    x_ref, f_ref = y0, f(t, y0, args)
    f0n = jnp.max(jnp.abs(f_ref))
    p = jnp.zeros(())  # no parameter: d/dp is a zero column, dropped below

    def evaluate(X, T):
        G, A, M, _ = _system(f, t, None, args, X, T, p, x_ref, f_ref, n_seg)
        return G, A[:, :-1], M

    def done(G, X):
        return jnp.max(jnp.abs(G[:-1])) <= spec.tol * (1 + jnp.max(jnp.abs(X)))

    def cond(c):
        k, X, T, G, A, M, stop = c
        return (k < spec.max_iter) & ~stop

    def body(c):
        k, X, T, G, A, M, _ = c
        dz = jnp.linalg.solve(A, -G)
        # A step larger than the orbit itself (a nearly singular Newton matrix) is cut to that size:
        # a full step would throw the state off the cycle's basin for Newton.
        size = 0.5 * (1.0 + jnp.max(jnp.abs(X)))
        cut = jnp.minimum(1.0, size / jnp.maximum(jnp.max(jnp.abs(dz[:-1])), 1e-300))
        cut = jnp.minimum(cut, 0.5 * T / jnp.maximum(jnp.abs(dz[-1]), 1e-300))
        dz = cut * dz
        X1, T1 = X + dz[:-1].reshape(m, n), T + dz[-1]
        G1, A1, M1 = evaluate(X1, T1)
        runaway = ~((T1 > T0 / spec.period_ratio) & (T1 < T0 * spec.period_ratio))
        bad = ~jnp.all(jnp.isfinite(G1)) | ~jnp.all(jnp.isfinite(dz))
        return k + 1, X1, T1, G1, A1, M1, runaway | bad | done(G1, X1)

    X0 = _start_segments(f, t, args, y0, T0, m, n_seg)
    G0, A0, M0 = evaluate(X0, T0)
    c = jax.lax.while_loop(cond, body, (jnp.asarray(0), X0, T0, G0, A0, M0,
                                        done(G0, X0) | ~jnp.all(jnp.isfinite(G0))))
    k, X, T, G, _, M, _ = c
    finite = jnp.all(jnp.isfinite(G)) & jnp.all(jnp.isfinite(X)) & jnp.isfinite(T)
    conv = done(G, X) & finite
    fx = f(t, X[0], args)
    collapsed = jnp.max(jnp.abs(fx)) * T <= COLLAPSE_TOL * (1 + jnp.max(jnp.abs(X[0])))
    runaway = ~((T > T0 / spec.period_ratio) & (T < T0 * spec.period_ratio))
    # A k-fold traversal of a shorter cycle also solves phi_T(x) = x, with multipliers mu^k: the orbit
    # then crosses its section back at x within the first 0.9 T (to the crossing's linear
    # interpolation, O(h^2); 1e-3 of the excursion flags only cycles that nearly close twice as well).
    Tk, shorter = _first_return(f, t, args, X[0], T / spec.steps, int(0.9 * spec.steps), 1e-3)
    status = jnp.where(
        f0n <= EQUILIBRIUM_TOL * (1 + jnp.max(jnp.abs(y0))), CycleStatus.EQUILIBRIUM,
        jnp.where(~finite, CycleStatus.NONFINITE,
                  jnp.where(runaway, CycleStatus.PERIOD_RUNAWAY,
                            jnp.where(conv & collapsed, CycleStatus.EQUILIBRIUM,
                                      jnp.where(conv & shorter, CycleStatus.MULTIPLE,
                                                jnp.where(conv, CycleStatus.CONVERGED,
                                                          CycleStatus.NEWTON_FAILED))))))
    return X[0], T, M, fx, jnp.max(jnp.abs(G[:-1])), k, status.astype(jnp.int32)


@eqx.filter_jit
def _find_lanes(f, t, args, in_axes, Y0, T0, guess, spec: Shooting, search: bool = True):
    """``search`` (static): some lane has no guess. Under vmap a lane's first-return loop would run to
    ``max_return_time`` whatever ``guess`` says (``where`` does not skip work): up to 1e5 RK4 steps a lane."""
    def lane(y0, T0, guess, a):
        if search:
            Tr, found = _first_return(f, t, a, y0, jnp.asarray(spec.return_dt, y0.dtype),
                                      int(round(spec.max_return_time / spec.return_dt)), spec.return_tol)
        else:
            Tr, found = T0, jnp.asarray(True)
        Tg = jnp.where(guess, T0, Tr)
        ok = jnp.where(guess, True, found)
        x, T, M, fx, r, k, st = _newton_lane(f, t, a, y0, jnp.where(ok, Tg, 1.0), spec)
        st = jnp.where(ok | (st == CycleStatus.EQUILIBRIUM), st, CycleStatus.NO_RETURN)
        return x, T, M, fx, r, k, st, Tg

    return jax.vmap(lane, in_axes=(0, 0, 0, in_axes))(Y0, T0, guess, args)


def floquet(M: Float[ArrayLike, "*batch n n"], fx: Float[ArrayLike, "*batch n"]) -> tuple[np.ndarray, np.ndarray]:
    """The Floquet multipliers of a monodromy ``M`` at a point of its cycle where the field is ``fx``.

    Returns ``(mu, trivial_error)``: ``mu[..., 0]`` the trivial multiplier
    (the eigenvalue of ``M`` whose eigenvector is most nearly parallel to
    ``fx``), ``mu[..., 1:]`` the eigenvalues of ``Q^T M Q`` on ``fx``'s
    orthogonal complement, by descending modulus (see the module's docstring);
    ``trivial_error = |mu[..., 0] - 1|``. NumPy in, NumPy out.

    Arguments:
        M: the monodromy matrix (shape ``(..., n, n)``), the flow's Jacobian over one period.
        fx: the field at the point of the cycle where ``M`` was computed (shape ``(..., n)``).

    Returns:
        ``(mu, trivial_error)`` as above.
    """
    M = np.asarray(M, float)
    fx = np.asarray(fx, float)
    ok = np.all(np.isfinite(M), axis=(-2, -1)) & np.all(np.isfinite(fx), axis=-1) & (np.abs(fx).max(-1) > 0)
    Ms = np.where(ok[..., None, None], M, np.eye(M.shape[-1]))
    fs = np.where(ok[..., None], fx, 1.0)
    fh = fs / np.linalg.norm(fs, axis=-1, keepdims=True)
    U = np.linalg.svd(fh[..., :, None])[0]  # columns 1.. span fh's complement
    Q = U[..., :, 1:]
    red = np.swapaxes(Q, -1, -2) @ Ms @ Q
    mu_nt = np.linalg.eigvals(red) if red.shape[-1] else np.zeros(red.shape[:-1], complex)
    order = np.argsort(-np.abs(mu_nt), axis=-1, kind="stable")
    mu_nt = np.take_along_axis(mu_nt, order, -1)
    ev, V = np.linalg.eig(Ms)
    align = np.abs(np.einsum("...ij,...i->...j", V, fh)) / np.linalg.norm(V, axis=-2)
    k = np.argmax(align, axis=-1)
    triv = np.take_along_axis(ev, k[..., None], -1)
    mu = np.concatenate([triv, mu_nt], axis=-1)
    mu = np.where(ok[..., None], mu, np.nan + 0j)
    return mu, np.abs(mu[..., 0] - 1.0)


def _check_state(y0, name="y0") -> jnp.ndarray:
    y = np.asarray(y0, dtype=float)
    if y.ndim != 1 or not y.size or not np.all(np.isfinite(y)):
        raise CycleError(f"{name} must be a finite 1-D state, got shape {y.shape}")
    return jnp.asarray(y)


def _check_period(T) -> float:
    try:
        T = float(T)
    except (TypeError, ValueError):
        raise CycleError(f"period_guess must be a positive number, got {T!r}") from None
    if not (math.isfinite(T) and T > 0):
        raise CycleError(f"period_guess must be positive and finite, got {T!r}")
    return T


def find_cycles(
    f: Callable,
    y0s: Float[ArrayLike, "lanes n"],
    args: PyTree = None,
    *,
    in_axes: PyTree = None,
    period_guess: float | Float[ArrayLike, " lanes"] | None = None,
    t: float = 0.0,
    spec: Shooting | None = None,
    backend: str = "auto",
    **settings: Any,
) -> Cycle:
    """Cycles of ``dy/dt = f(t, y, args)`` near each of ``y0s``, one per lane, with their Floquet multipliers.

    Newton shooting on (states, period) with a Poincaré phase condition
    through each start (see the module's docstring). Where ``period_guess``
    is None, each lane's guess is the first return of its orbit to the
    section through its start. A lane that finds no cycle gets a
    :class:`CycleStatus` and NaN values, never an exception: the batch never
    raises for one bad lane.

    Arguments:
        f: the (autonomous) vector field ``f(t, y, args)``, pure and traceable by JAX.
        y0s: starting states (lanes, n), e.g. the ``final_state`` of a Lyapunov run.
        args: the field's parameters (any PyTree).
        in_axes: which leaves of ``args`` carry a lane axis (``jax.vmap``'s
            convention; None: shared), as in ``lyapunov_batch``.
        period_guess: a positive period for every lane, one per lane, or None.
        t: the time at which the field is evaluated.
        spec: a :class:`Shooting`, or its fields as keyword ``settings``.
        backend: "auto" (native on the CPU where numba is installed, for single shooting from a
            ``period_guess``; else XLA), "native" or "xla". The native Newton's flow is
            :mod:`helijax._native.flow`, about 30x XLA's per step on the CPU; the two agree to rounding.

    Returns a :class:`Cycle` of NumPy arrays with a leading lane axis.
    """
    spec = Shooting.make(spec, settings)
    Y0 = np.asarray(y0s, dtype=float)
    if Y0.ndim != 2 or Y0.shape[0] == 0 or Y0.shape[1] == 0:
        raise CycleError(f"y0s must be (lanes, n) with at least one lane, got shape {Y0.shape}")
    if not np.all(np.isfinite(Y0)):
        raise CycleError(f"y0s must be finite (lane {int(np.argmax(~np.isfinite(Y0).all(1)))} is not)")
    L = Y0.shape[0]
    if period_guess is None:
        T0, guess = np.ones(L), np.zeros(L, bool)
    else:
        try:
            T0 = np.broadcast_to(np.asarray(period_guess, dtype=float), (L,)).copy()
        except (TypeError, ValueError):
            T0 = None
        if T0 is None or not np.all(np.isfinite(T0) & (T0 > 0)):
            raise CycleError(f"period_guess must be positive and finite (one number, or one per lane), "
                             f"got {period_guess!r}")
        guess = np.ones(L, bool)
    a = _as_arrays(args)
    with traceable(f):
        # The native Newton serves single shooting from given periods (the first-return guess is XLA's).
        if native_wanted(backend, spec, guess.all(), " from a period_guess per lane; use backend='xla' for "
                                                     "segments > 1 or the first-return guess"):
            try:
                return _assemble(*_find_lanes_native(f, t, a, in_axes, Y0, T0, spec), spec)
            except native_unsupported() as exc:
                native_unavailable(backend, exc, stacklevel=2)
        x, T, M, fx, r, k, st, _ = (np.asarray(o) for o in _find_lanes(
            f, t, a, in_axes, jnp.asarray(Y0), jnp.asarray(T0), jnp.asarray(guess), spec, not bool(guess.all())))
    return _assemble(x, T, M, fx, r, k, st, spec)


def native_wanted(backend: str, spec: Shooting, single: bool = True,
                  why: str = "; use backend='xla' for segments > 1") -> bool:
    """Whether a cycle computation takes the native path: ``backend`` resolves to native and ``single`` (its own
    condition, e.g. periods given) holds with single shooting. Where they do not, an explicit ``"native"`` gets a
    one-line :class:`CycleError` (``why`` says what to do); ``"auto"`` takes XLA silently."""
    from .._engine import resolve_backend

    if resolve_backend(backend) != "native":
        return False
    if spec.segments != 1 or not single:
        if backend == "native":
            raise CycleError(f"backend 'native' does single shooting{why}")
        return False
    return True


def native_unavailable(backend: str, exc: Exception, stacklevel: int = 3) -> None:
    """The field could not be transcribed (``exc``, a ``codegen.Unsupported``): a one-line :class:`CycleError` for an
    explicit ``"native"``, a warning for ``"auto"``, which then falls back to XLA (as the engine does)."""
    if backend == "native":
        raise CycleError(f"backend 'native' cannot compile this field: {exc}") from None
    warnings.warn(f"helijax: native backend unavailable for this field ({exc}); using XLA", stacklevel=stacklevel + 1)


def native_unsupported() -> type[Exception]:
    """``codegen.Unsupported``, imported when first needed (numba-free imports of this module)."""
    from .._native.codegen import Unsupported
    return Unsupported


def _lane_args(args: PyTree, in_axes: PyTree, L: int):
    """``take(idx) -> (args of those lanes, their in_axes)``: lane-axis leaves (at 0) indexed; checked once."""
    leaves, tdef = jax.tree_util.tree_flatten(args)
    if in_axes is None:
        axes = [None] * len(leaves)
    else:
        try:
            axes = tdef.flatten_up_to(in_axes)
        except (ValueError, TypeError):
            # in_axes with None leaves (batch_axes' output): flatten it with None as a leaf.
            ax_leaves, ax_def = jax.tree_util.tree_flatten(in_axes, is_leaf=lambda x: x is None)
            if ax_def.num_leaves != tdef.num_leaves:
                raise CycleError(f"in_axes does not match args ({ax_def.num_leaves} axes for {tdef.num_leaves} "
                                 "leaves); use helijax.batch_axes(args)") from None
            axes = ax_leaves
    for ax, leaf in zip(axes, leaves):
        if ax not in (None, 0):
            raise CycleError(f"in_axes must be 0 or None per leaf, got {ax!r}")
        if ax == 0 and (np.ndim(leaf) < 1 or np.shape(leaf)[0] != L):
            raise CycleError(f"a leaf of args with in_axes 0 has shape {np.shape(leaf)}, not ({L}, ...) lanes")
    tree_axes = tdef.unflatten(axes)
    # Indexed on the host: a JAX gather compiles anew for every number of lanes, and the native Newton takes
    # a new number at every iteration (measured: 554 compiles, 28 s of the full Fig. 6c map's 200 s).
    host = [np.asarray(leaf) if ax == 0 else leaf for ax, leaf in zip(axes, leaves)]

    def take(idx):
        return tdef.unflatten([leaf[idx] if ax == 0 else leaf for ax, leaf in zip(axes, host)]), tree_axes
    return take


def host_scalars(args: PyTree) -> PyTree:
    """``args`` with its 0-d float leaves as Python floats, as a sweep's parameters hold them: the native kernel
    bakes a Python zero into its code (``_native.kernel.lane_leaves``), so the continuations' arrays and a
    sweep's floats then share one kernel, compiled once per field and cached on disk (about 10 s each, cold)."""
    return jax.tree_util.tree_map(
        lambda x: float(x) if np.ndim(x) == 0 and np.issubdtype(np.asarray(x).dtype, np.floating) else x, args)


@eqx.filter_jit
def _fields(f, t, args, in_axes, Y):
    return jax.vmap(lambda y, a: f(t, y, a), in_axes=(0, in_axes))(Y, args)


@eqx.filter_jit
def _returns_within(f, t, args, in_axes, Y, dt, n_max, rtol):
    # n_max traced: one compile serves every number of steps per period.
    return jax.vmap(lambda y, a, h: _first_return(f, t, a, y, h, n_max, rtol), in_axes=(0, in_axes, 0))(Y, args, dt)


#: Lanes per XLA call of the native Newton's helpers (the fields, the k-fold traversal test): one width, one
#: compile. On the CPU XLA's cost per lane does not fall with the width; a power of two per call compiled up to
#: six widths (2-3 s each) in the full Fig. 6c map.
HELPER_LANES = 64


def _padded(fn, take, in_axes, idx, *arrays):
    """``fn(args, in_axes, *arrays)`` on the lanes ``idx`` in calls of HELPER_LANES lanes (the last padded), joined."""
    parts = []
    for lo in range(0, len(idx), HELPER_LANES):
        part = idx[lo:lo + HELPER_LANES]
        pad = np.concatenate([part, np.full(HELPER_LANES - len(part), part[-1])])
        out = fn(take(pad), in_axes, *(jnp.asarray(a[pad]) for a in arrays))
        parts.append(jax.tree_util.tree_map(lambda o, m=len(part): np.asarray(o)[:m], out))
    return jax.tree_util.tree_map(lambda *o: np.concatenate(o), *parts)


def _find_lanes_native(f, t, args, in_axes, Y0, T0, spec: Shooting):
    """:func:`_newton_lane` on every lane at once, its flow in native code (:mod:`helijax._native.flow`).

    The same iteration, cuts and statuses, with single shooting (``segments`` 1) from given periods; the
    monodromy is the native variational flow's, equal to XLA's ``jax.jacfwd`` to rounding. Each lane
    stops on its own: a converged lane costs no further steps, where a vmapped loop runs every lane of its
    batch until the last one stops (and a batch of few lanes is padded). Returns ``_assemble``'s inputs.
    """
    from .._native.flow import variational_flow

    L, n = Y0.shape
    take_axes = _lane_args(args, in_axes, L)
    take = lambda idx: take_axes(idx)[0]  # noqa: E731  (in_axes stays the caller's)
    every = np.arange(L)
    tt = jnp.asarray(t, float)
    f_ref = _padded(lambda a, ax, Y: _fields(f, tt, a, ax, Y), take, in_axes, every, Y0)
    f0n = np.max(np.abs(f_ref), axis=1)

    def evaluate(idx, X, T):
        with np.errstate(all="ignore"):
            Y, Jx, JT = variational_flow(f, X, T, host_scalars(take(idx)), in_axes, t=float(t), steps=spec.steps)
            G = np.concatenate([Y - X, np.sum(f_ref[idx] * (X - Y0[idx]), axis=1, keepdims=True)], axis=1)
            A = np.zeros((len(idx), n + 1, n + 1))
            A[:, :n, :n] = Jx - np.eye(n)
            A[:, :n, n] = JT
            A[:, n, :n] = f_ref[idx]
        return G, A, Jx

    def done(G, X):
        return np.max(np.abs(G[:, :-1]), axis=1) <= spec.tol * (1 + np.max(np.abs(X), axis=1))

    X, T = Y0.astype(float).copy(), T0.astype(float).copy()
    G, A, M = evaluate(every, X, T)
    stop = done(G, X) | ~np.all(np.isfinite(G), axis=1)
    k = np.zeros(L, np.int64)
    while True:
        i = np.flatnonzero(~stop & (k < spec.max_iter))
        if not len(i):
            break
        dz = _solve(A[i], -G[i])
        with np.errstate(all="ignore"):
            # As _newton_lane: a step larger than the orbit (a nearly singular Newton matrix) is cut to its size.
            size = 0.5 * (1.0 + np.max(np.abs(X[i]), axis=1))
            cut = np.minimum(1.0, size / np.maximum(np.max(np.abs(dz[:, :-1]), axis=1), 1e-300))
            cut = np.minimum(cut, 0.5 * T[i] / np.maximum(np.abs(dz[:, -1]), 1e-300))
            dz = cut[:, None] * dz
            X1, T1 = X[i] + dz[:, :-1], T[i] + dz[:, -1]
        G1, A1, M1 = evaluate(i, X1, T1)
        runaway = ~((T1 > T0[i] / spec.period_ratio) & (T1 < T0[i] * spec.period_ratio))
        bad = ~np.all(np.isfinite(G1), axis=1) | ~np.all(np.isfinite(dz), axis=1)
        X[i], T[i], G[i], A[i], M[i] = X1, T1, G1, A1, M1
        k[i] += 1
        stop[i] = runaway | bad | done(G1, X1)
    finite = np.all(np.isfinite(G), axis=1) & np.all(np.isfinite(X), axis=1) & np.isfinite(T)
    conv = done(G, X) & finite
    fx = _padded(lambda a, ax, Y: _fields(f, tt, a, ax, Y), take, in_axes, every, np.where(finite[:, None], X, 0.0))
    fx = np.where(finite[:, None], fx, np.nan)
    with np.errstate(invalid="ignore"):
        collapsed = np.max(np.abs(fx), axis=1) * T <= COLLAPSE_TOL * (1 + np.max(np.abs(X), axis=1))
        runaway = ~((T > T0 / spec.period_ratio) & (T < T0 * spec.period_ratio))
    # The k-fold traversal test of _newton_lane, on the lanes it can decide.
    shorter = np.zeros(L, bool)
    j = np.flatnonzero(conv & ~runaway & ~collapsed)
    if len(j):
        _, hit = _padded(lambda a, ax, Y, h: _returns_within(f, tt, a, ax, Y, h, jnp.asarray(int(0.9 * spec.steps)),
                                                             1e-3),
                         take, in_axes, j, X, T / spec.steps)
        shorter[j] = hit
    status = np.select(
        [f0n <= EQUILIBRIUM_TOL * (1 + np.max(np.abs(Y0), axis=1)), ~finite, runaway, conv & collapsed,
         conv & shorter, conv],
        [CycleStatus.EQUILIBRIUM, CycleStatus.NONFINITE, CycleStatus.PERIOD_RUNAWAY, CycleStatus.EQUILIBRIUM,
         CycleStatus.MULTIPLE, CycleStatus.CONVERGED], CycleStatus.NEWTON_FAILED)
    return X, T, M, fx, np.max(np.abs(G[:, :-1]), axis=1), k, status.astype(np.int32)


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched ``A x = b``; a singular lane gets NaN (as XLA's LU gives non-finite values), not an exception."""
    try:
        return np.linalg.solve(A, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(b.shape, np.nan)
        for q in range(len(A)):
            try:
                out[q] = np.linalg.solve(A[q], b[q])
            except np.linalg.LinAlgError:
                pass
        return out


def _assemble(x, T, M, fx, r, k, st, spec) -> Cycle:
    mu, terr = floquet(M, fx)
    st = np.array(st, dtype=np.int32)
    good = st == CycleStatus.CONVERGED
    st[good & ~(terr <= spec.trivial_tol)] = CycleStatus.INACCURATE
    keep = (st == CycleStatus.CONVERGED) | (st == CycleStatus.INACCURATE)
    nan = np.nan
    return Cycle(state=np.where(keep[..., None], x, nan), period=np.where(keep, T, nan),
                 multipliers=np.where(keep[..., None], mu, nan + 0j), status=st, residual=np.asarray(r),
                 iterations=np.asarray(k, np.int32), trivial_error=np.where(keep, terr, nan),
                 steps=spec.steps, segments=spec.segments)


def find_cycle(
    f: Callable,
    y0: Float[ArrayLike, " n"],
    args: PyTree = None,
    *,
    period_guess: float | None = None,
    t: float = 0.0,
    spec: Shooting | None = None,
    **settings: Any,
) -> Cycle:
    """The cycle of ``dy/dt = f(t, y, args)`` through (near) ``y0``, its period and Floquet multipliers.

    One lane of :func:`find_cycles`. Bad input raises :class:`CycleError`
    (a ValueError), one line: a non-positive period guess, an equilibrium
    given as a cycle (``max|f(y0)|`` ~ 0), a state far from any cycle (its
    orbit never returns near it within ``max_return_time``). A search that
    fails otherwise returns its ``status`` (NEWTON_FAILED, PERIOD_RUNAWAY,
    ...): check ``cycle.converged``.

    Arguments:
        f: the (autonomous) vector field ``f(t, y, args)``.
        y0: a state on or near the cycle, e.g. the end of a long run.
        args: the field's parameters.
        period_guess: the period's guess; None takes the first return of the orbit from ``y0``.
        t: the time at which the field is evaluated.
        spec: a :class:`Shooting`, or its fields as keyword ``settings``.
    """
    spec = Shooting.make(spec, settings)
    y = _check_state(y0)
    if period_guess is not None:
        _check_period(period_guess)
    a = _as_arrays(args)
    with traceable(f):
        fy = np.asarray(f(t, y, a))
    if not np.all(np.isfinite(fy)):
        raise CycleError(f"f(y0) is not finite: {fy.tolist()}")
    if np.max(np.abs(fy)) <= EQUILIBRIUM_TOL * (1 + np.max(np.abs(np.asarray(y)))):
        raise CycleError(f"y0 is an equilibrium (max|f(y0)| = {np.max(np.abs(fy)):.3g}), not a point of a cycle; "
                         "start from a state on the orbit, or continue_cycle from a Hopf point")
    c = find_cycles(f, np.asarray(y)[None], args, period_guess=period_guess, t=t, spec=spec)
    c = jax.tree_util.tree_map(lambda v: v[0], c)
    if int(c.status) == CycleStatus.NO_RETURN:
        raise CycleError(f"no cycle near y0: its orbit never returned near it within max_return_time = "
                         f"{spec.max_return_time:g} (give period_guess, or start on the attractor)")
    return c
