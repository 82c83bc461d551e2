"""Curves of cycle bifurcations in two parameters: a period doubling, a Neimark-Sacker point or a fold of cycles
continued by pseudo-arclength in ``(p1, p2)`` on the shooting system augmented by the bifurcation condition.

The unknowns are the shooting states ``X`` (``segments`` of them), the period ``T``, both parameters and
the critical eigenvector; the equations are the shooting system of :mod:`.shooting` (``phi_i(X_i) =
X_{i+1}`` and the Poincaré phase condition) and, with ``M`` the monodromy at ``X_0`` (Kuznetsov, Elements
of Applied Bifurcation Theory, 3rd ed., Sect. 10.3; the extended systems of AUTO-07p and MatCont):

* period doubling: ``(M + I) v = 0``, ``c . v = 1`` (a multiplier at -1);
* Neimark-Sacker: ``M v = e^{i theta} v`` for a complex ``v = v_r + i v_i``, written in real form,
  with ``conj(c) . v = 1`` (two real conditions) and the angle ``theta`` an unknown (a pair
  ``e^{+-i theta}`` on the unit circle);
* fold of cycles: ``A w = 0``, ``c . w = 1``, ``A`` the square Jacobian of the shooting system in
  ``(X, T)`` (a second multiplier at +1: the cycle is not isolated at fixed parameters).

In XLA the Jacobian of the whole system is ``jax.jacfwd`` through the RK4 flow and its own ``jacfwd`` (the
monodromy), so Newton converges quadratically on the discretised map. On the CPU (``backend="auto"``, single
shooting) the corrector runs on the native variational flow instead (:mod:`.native_system`): the same
residual, the monodromy and d/dT exact, and the derivatives in the parameters and the monodromy's by central
differences (about 1e-10 relative: the same root, reached at nearly the same rate; 15x faster on the tests' curves, most of
it XLA's compile of the nested ``jacfwd``). The normalising vector ``c``
and the phase reference are the previous point's, so both follow the curve. At every point the
multipliers are recomputed from ``M`` by :func:`.shooting.floquet`, independently of the augmented
equations: ``CycleCurve.condition`` measures how well the condition holds there.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Complex, Float, PyTree

from .continuation import ContinuationError, _as_arrays, _check_span, _field_of, _get, _pscale, _set, field_at
from .._lyapunov import traceable
from . import native_system
from .cycle_branches import CycleEvent, _Loop, orbit_distance
from .shooting import COLLAPSE_TOL, CycleError, Shooting, _start_segments, _system, floquet

#: The kinds of curves, by the CycleEvent kind they start from.
CURVE_KINDS = {"period_doubling": "period_doubling", "neimark_sacker": "neimark_sacker", "fold": "cycle_fold"}
#: A Neimark-Sacker curve stops where its angle comes within this of 0 (1:1 resonance) or pi (1:2); the point
#: that came that close is dropped: there the pair nearly merges (with the trivial multiplier too, at 1:1),
#: and the eigenvalues recomputed from M are no better than the square root of their error.
RESONANCE_ANGLE = 0.05
#: A curve stops (``end == "inaccurate"``) where ``|M f(x) - f(x)| / |f(x)|`` passes this: the discrete flow no
#: longer keeps the field invariant along the cycle, so its cycle is not the flow's (raise ``steps``). On the
#: helicopter's period-doubling curves, 256 steps per period reach 1e-3..1e-1 where the period grows past ~2 s,
#: while a refinement to 1024 steps leaves a shooting residual of 1e-2..5 there.
MAX_DEFECT = 1e-4


class CycleCurve(eqx.Module):
    """A curve of period doublings, Neimark-Sacker points or folds of cycles in the plane of two parameters.

    ``points[:, 0]`` is ``parameters[0]``, ``points[:, 1]`` ``parameters[1]``; ``states`` the cycle's
    point on its phase section, ``periods`` its period, ``angles`` the critical multiplier's argument
    (Neimark-Sacker: ``theta`` in (0, pi), the torus's rotation number times 2 pi; period doubling: pi;
    fold: 0), ``multipliers`` the Floquet multipliers recomputed from the monodromy at each point
    (trivial first, as in :class:`.shooting.Cycle`), ``residual`` the max-norm of the extended system.
    ``end`` says why the curve stops: ``"box"`` (it left the box; its first point past the edge is
    kept), ``"max_steps"``, ``"corrector failed"``, ``"closed"`` (it came back to its first point: a
    closed curve, traced once), ``"inaccurate"`` (the flow's invariance defect ``|M f - f| / |f|`` passed
    ``MAX_DEFECT``: too few RK4 steps for this cycle; that point is not kept), ``"resonance 1:1"`` / ``"resonance 1:2"`` (a Neimark-Sacker angle came
    within ``RESONANCE_ANGLE`` of 0 or pi: the curve meets a fold or a period-doubling curve; that last
    point is not kept), ``"period bound"``,
    ``"equilibrium"`` (the cycle shrank onto an equilibrium). ``kind`` is ``"period_doubling"``,
    ``"neimark_sacker"`` or ``"cycle_fold"``; ``steps`` (RK4 steps per period) and ``segments``
    (shooting segments) are the discretisation of every point.
    """

    kind: str = eqx.field(static=True)
    parameters: tuple[str, str] = eqx.field(static=True)
    points: Float[Array, "m 2"]
    states: Float[Array, "m n"]
    periods: Float[Array, " m"]
    angles: Float[Array, " m"]
    multipliers: Complex[Array, "m n"]
    residual: Float[Array, " m"]
    end: str = eqx.field(static=True)
    steps: int = eqx.field(static=True)
    segments: int = eqx.field(static=True)

    def __len__(self) -> int:
        return int(np.asarray(self.points).shape[0])

    @property
    def condition(self) -> Float[Array, " m"]:
        """How far each point's recomputed multipliers are from the bifurcation condition.

        Period doubling: ``min |mu + 1|``; Neimark-Sacker: ``| |mu| - 1 |`` of the nontrivial multiplier
        nearest ``e^{i angle}``; fold: ``min |mu - 1|`` over the nontrivial multipliers.
        """
        mu = np.asarray(self.multipliers)[:, 1:]
        if self.kind == "period_doubling":
            return np.min(np.abs(mu + 1.0), axis=1)
        if self.kind == "cycle_fold":
            return np.min(np.abs(mu - 1.0), axis=1)
        target = np.exp(1j * np.asarray(self.angles))[:, None]
        k = np.argmin(np.abs(mu - target), axis=1)
        return np.abs(np.abs(mu[np.arange(len(k)), k]) - 1.0)

    def describe(self) -> dict[str, Any]:
        pts = np.asarray(self.points)
        return {"kind": self.kind, "parameters": list(self.parameters), "n_points": len(self), "end": self.end,
                "first": pts[0].tolist() if len(pts) else None, "last": pts[-1].tolist() if len(pts) else None,
                "period": [float(np.min(self.periods)), float(np.max(self.periods))] if len(pts) else None,
                "max_residual": float(np.max(self.residual)) if len(pts) else None,
                "max_condition": float(np.max(self.condition)) if len(pts) else None}


# ---------------------------------------------------------------------------
# The extended system (jittable)
# ---------------------------------------------------------------------------

def _extra_size(kind: str, m: int, n: int) -> int:
    return {"period_doubling": n, "neimark_sacker": 2 * n + 1, "cycle_fold": m * n + 1}[kind]


def _residual(f, t, flds, args, kind, m, n, n_seg, z, p0, pscale, x_ref, f_ref, c):
    """The extended system ``F(z)`` (length ``len(z) - 1``), and the monodromy and shooting Jacobian at ``z``."""
    X, T = z[:m * n].reshape(m, n), z[m * n]
    p = p0 + pscale * z[m * n + 1:m * n + 3]
    a = _set(_set(args, flds[0], p[0]), flds[1], p[1])
    G, A, M, _ = _system(f, t, None, a, X, T, jnp.zeros(()), x_ref, f_ref, n_seg)
    e = z[m * n + 3:]
    if kind == "period_doubling":
        extra = jnp.concatenate([M @ e + e, jnp.dot(c, e)[None] - 1.0])
    elif kind == "neimark_sacker":
        vr, vi, th = e[:n], e[n:2 * n], e[2 * n]
        cr, ci = c[:n], c[n:]
        co, si = jnp.cos(th), jnp.sin(th)
        extra = jnp.concatenate([M @ vr - co * vr + si * vi, M @ vi - si * vr - co * vi,
                                 (jnp.dot(cr, vr) + jnp.dot(ci, vi) - 1.0)[None],
                                 (jnp.dot(cr, vi) - jnp.dot(ci, vr))[None]])
    else:
        Axt = A[:, :-1]
        extra = jnp.concatenate([Axt @ e, jnp.dot(c, e)[None] - 1.0])
    return jnp.concatenate([G, extra]), M


@eqx.filter_jit
def _correct(f, t, flds, args, kind, m, n, n_seg, z_pred, tau, p0, pscale, x_ref, f_ref, c, tol, max_iter):
    """Newton on ``(F(z), tau . (z - z_pred)) = 0``; returns ``(z, ok, iterations, DF, M, max|F|)``."""
    def F(z):
        return _residual(f, t, flds, args, kind, m, n, n_seg, z, p0, pscale, x_ref, f_ref, c)

    def evaluate(z):
        DF, (H, M) = jax.jacfwd(lambda zz: (lambda H, M: (H, (H, M)))(*F(zz)), has_aux=True)(z)
        return H, DF, M

    def small(H, z):
        return jnp.max(jnp.abs(H)) <= tol * (1 + jnp.max(jnp.abs(z[:m * n])))

    def cond(s):
        k, z, H, DF, M, stop = s
        return (k < max_iter) & ~stop

    def body(s):
        k, z, H, DF, M, _ = s
        B = jnp.vstack([DF, tau[None]])
        dz = jnp.linalg.solve(B, -jnp.concatenate([H, jnp.dot(tau, z - z_pred)[None]]))
        z1 = z + dz
        H1, DF1, M1 = evaluate(z1)
        bad = ~jnp.all(jnp.isfinite(H1)) | ~jnp.all(jnp.isfinite(dz))
        conv = small(H1, z1) & (jnp.max(jnp.abs(dz)) <= 1e-7 * (1 + jnp.max(jnp.abs(z1))))
        return k + 1, z1, H1, DF1, M1, bad | conv

    H0, DF0, M0 = evaluate(z_pred)
    k, z, H, DF, M, _ = jax.lax.while_loop(cond, body, (jnp.asarray(0), z_pred, H0, DF0, M0, jnp.asarray(False)))
    ok = small(H, z) & jnp.all(jnp.isfinite(H)) & (jnp.abs(jnp.dot(tau, z - z_pred)) <= 1e-8 * (1 + jnp.max(jnp.abs(z))))
    return z, ok, k, DF, M, jnp.max(jnp.abs(H))


# ---------------------------------------------------------------------------
# Host-side driver
# ---------------------------------------------------------------------------

def _extended_native(kind, G, A, M, dM, dJT, e, c):
    """The extended system ``F`` (as :func:`_residual`, one segment) and its Jacobian from the shooting system
    ``(G, A, M)`` and the derivatives of ``M`` and ``dY/dT`` along the unknowns ``(x, T, q)`` (``dM``, ``dJT``:
    :func:`.native_system.shooting_with_derivatives`). Columns: ``(x, T, q1, q2, e)``."""
    n = M.shape[0]
    nu = dM.shape[0]  # n + 3
    I = np.eye(n)
    if kind == "period_doubling":
        extra = np.concatenate([M @ e + e, [np.dot(c, e) - 1.0]])
        du = np.concatenate([np.einsum("jab,b->aj", dM, e), np.zeros((1, nu))])
        de = np.vstack([M + I, c[None]])
    elif kind == "neimark_sacker":
        vr, vi, th = e[:n], e[n:2 * n], e[2 * n]
        cr, ci = c[:n], c[n:]
        co, si = np.cos(th), np.sin(th)
        extra = np.concatenate([M @ vr - co * vr + si * vi, M @ vi - si * vr - co * vi,
                                [np.dot(cr, vr) + np.dot(ci, vi) - 1.0, np.dot(cr, vi) - np.dot(ci, vr)]])
        du = np.concatenate([np.einsum("jab,b->aj", dM, vr), np.einsum("jab,b->aj", dM, vi), np.zeros((2, nu))])
        de = np.zeros((2 * n + 2, 2 * n + 1))
        de[:n, :n], de[:n, n:2 * n], de[:n, -1] = M - co * I, si * I, si * vr + co * vi
        de[n:2 * n, :n], de[n:2 * n, n:2 * n], de[n:2 * n, -1] = -si * I, M - co * I, -co * vr + si * vi
        de[2 * n, :n], de[2 * n, n:2 * n] = cr, ci
        de[2 * n + 1, :n], de[2 * n + 1, n:2 * n] = -ci, cr
    else:
        Axt = A[:, :-2]  # (x, T) columns, the parameters' dropped
        extra = np.concatenate([Axt @ e, [np.dot(c, e) - 1.0]])
        du = np.concatenate([np.einsum("jab,b->aj", dM, e[:n]) + dJT.T * e[n], np.zeros((2, nu))])
        de = np.vstack([Axt, c[None]])
    H = np.concatenate([G, extra])
    DF = np.block([[A, np.zeros((A.shape[0], len(e)))], [du, de]])
    return H, DF


class _Curve:
    def __init__(self, f, t, flds, args, kind, spec: Shooting, n, p0, pscale, backend: str = "auto"):
        self.f, self.t, self.flds, self.args, self.kind, self.spec = f, t, flds, args, kind, spec
        self.m, self.n = spec.segments, n
        self.n_seg = spec.steps // self.m
        self.p0, self.pscale = np.asarray(p0, float), np.asarray(pscale, float)
        self.N = self.m * n + 3 + _extra_size(kind, self.m, n)
        self.backend, self.native = backend, None  # decided at the first correction

    def split(self, z):
        z = np.asarray(z)
        mn = self.m * self.n
        return (z[:mn].reshape(self.m, self.n), float(z[mn]), self.p0 + self.pscale * z[mn + 1:mn + 3], z[mn + 3:])

    def args_at(self, p):
        return _set(_set(self.args, self.flds[0], jnp.asarray(p[0])), self.flds[1], jnp.asarray(p[1]))

    def field(self, x, p):
        return np.asarray(field_at(self.f, self.t, self.flds, self.args, jnp.asarray(x), jnp.asarray(p, float)))

    def normaliser(self, e):
        """``c`` with ``c . v = 1`` (``conj(c) . v = 1`` for NS) for the current eigenvector: ``v / |v|^2``."""
        if self.kind == "neimark_sacker":
            v = e[:2 * self.n]
            return v / np.dot(v, v)
        return e / np.dot(e, e)

    def correct(self, z_pred, tau, ref, c, max_iter=15):
        if self.native is None:
            X, T, p, _ = self.split(z_pred)
            self.native = native_system.use_native(self.backend, self.spec, self.f, self.t, self.flds, self.args,
                                                   X[0], T, p)
        if self.native:
            return self._correct_native(np.asarray(z_pred, float), np.asarray(tau, float),
                                        (np.asarray(ref[0], float), np.asarray(ref[1], float)), np.asarray(c, float),
                                        max_iter)
        out = _correct(self.f, self.t, self.flds, self.args, self.kind, self.m, self.n, self.n_seg,
                       jnp.asarray(z_pred), jnp.asarray(tau), jnp.asarray(self.p0), jnp.asarray(self.pscale),
                       jnp.asarray(ref[0]), jnp.asarray(ref[1]), jnp.asarray(c), jnp.asarray(self.spec.tol),
                       int(max_iter))
        z, ok, k, DF, M, r = (np.asarray(o) for o in out)
        return z, bool(ok), int(k), DF, M, float(r)

    def _correct_native(self, z_pred, tau, ref, c, max_iter):
        """:func:`_correct` on the native flow, its second derivatives by central differences
        (:mod:`.native_system`): the same iteration and tests."""
        mn, tol = self.m * self.n, self.spec.tol

        def evaluate(z):
            X, T, p, e = self.split(z)
            G, A, M, dM, dJT = native_system.shooting_with_derivatives(
                self.f, self.t, self.flds, self.args, X[0], T, p, self.pscale, ref[0], ref[1], self.spec.steps)
            H, DF = _extended_native(self.kind, G, A, M, dM, dJT, e, c)
            return np.concatenate([H, [np.dot(tau, z - z_pred)]]), np.vstack([DF, tau[None]]), (H, DF, M)

        def small(H, z):
            return np.max(np.abs(H)) <= tol * (1 + np.max(np.abs(z[:mn])))

        z, _, (H, DF, M), k = native_system.newton(
            evaluate, z_pred, max_iter,
            lambda Hf, z, dz: small(Hf[:-1], z) and np.max(np.abs(dz)) <= 1e-7 * (1 + np.max(np.abs(z))))
        ok = small(H, z) and np.all(np.isfinite(H)) and abs(np.dot(tau, z - z_pred)) <= 1e-8 * (1 + np.max(np.abs(z)))
        return z, bool(ok), k, DF, M, float(np.max(np.abs(H)))

    def tangent(self, DF, tau_prev):
        B = np.vstack([DF, tau_prev[None]])
        rhs = np.zeros(self.N)
        rhs[-1] = 1.0
        try:
            tau = np.linalg.solve(B, rhs)
        except np.linalg.LinAlgError:
            tau = np.linalg.svd(DF)[2][-1]
            tau = tau * np.sign(np.dot(tau, tau_prev) or 1.0)
        return tau / np.linalg.norm(tau)


def _start(cv: _Curve, event: CycleEvent, p_start):
    """The first point: the event's cycle on ``segments`` segments and its critical eigenvector, and ``c``."""
    x0, T0 = np.asarray(event.state, float), float(event.period)
    a = cv.args_at(p_start)
    X = np.asarray(_start_segments(cv.f, cv.t, a, jnp.asarray(x0), jnp.asarray(T0), cv.m, cv.n_seg))
    fx = cv.field(X[0], p_start)
    n, mn = cv.n, cv.m * cv.n
    # The corrector with no iteration: the monodromy, and the shooting Jacobian in its first rows (one compile).
    z = np.concatenate([X.reshape(-1), [T0, 0.0, 0.0], np.zeros(_extra_size(cv.kind, cv.m, n))])
    _, _, _, DF, M, _ = cv.correct(z, np.eye(cv.N)[-1], (X[0], fx), np.ones(cv.N - mn - 3 - (cv.kind == "neimark_sacker")),
                                   max_iter=0)
    Axt = DF[:mn + 1, :mn + 1]
    if cv.kind == "period_doubling":
        e = np.linalg.svd(M + np.eye(n))[2][-1]
        e = e / np.linalg.norm(e)
    elif cv.kind == "cycle_fold":
        e = np.linalg.svd(Axt)[2][-1]
        e = e / np.linalg.norm(e)
    else:
        mu, V = np.linalg.eig(M)
        cand = np.flatnonzero(mu.imag > 1e-9 * max(1.0, float(np.abs(mu).max())))
        if not cand.size:
            raise CycleError(f"the neimark_sacker event at {event.parameter:g} has no complex multiplier pair "
                             f"(multipliers {np.round(mu, 6).tolist()})")
        k = cand[np.argmin(np.abs(np.abs(mu[cand]) - 1.0))]
        v = V[:, k] / np.linalg.norm(V[:, k])
        e = np.concatenate([v.real, v.imag, [float(np.angle(mu[k]))]])
    z = np.concatenate([X.reshape(-1), [T0, 0.0, 0.0], e])
    return z, (X[0], fx), cv.normaliser(e)


def continue_cycle_curve(
    f: Callable,
    event: CycleEvent,
    args: PyTree,
    parameters: tuple[str, str],
    span: tuple[float, float],
    *,
    free: int = 0,
    t: float = 0.0,
    spec: Shooting | None = None,
    ds: float = 1e-2,
    ds_min: float = 1e-7,
    ds_max: float = 0.2,
    dp_max: float | None = None,
    max_steps: int = 400,
    box: tuple[tuple[float, float], tuple[float, float]] | None = None,
    max_period: float | None = None,
    backend: str = "auto",
) -> CycleCurve:
    """Continue a period doubling, Neimark-Sacker point or fold of cycles in two parameters: its curve in their plane.

    Pseudo-arclength on the shooting system augmented by the bifurcation condition (see the module's
    docstring), from a located :class:`.cycle_branches.CycleEvent` of :func:`.cycle_branches.continue_cycle`.

    Arguments:
        f: the (autonomous) vector field ``f(t, y, args)``.
        event: a refined ``"period_doubling"``, ``"neimark_sacker"`` or ``"fold"`` event of a cycle branch.
        args: the parameters at the event: the branch's own parameter (one of ``parameters``) must hold
            ``event.parameter``; the other holds the value the branch was computed at.
        parameters: the two names, e.g. ``("I_y", "I_z")``.
        span: ``(start, end)`` of ``parameters[free]``; start must be its value in ``args``.
        free: which of the two spans the continuation (it heads toward ``span[1]`` first).
        t: the time at which the field is evaluated.
        spec: the :class:`.shooting.Shooting` discretisation (``steps``, ``segments``, ``tol``): use the branch's.
        ds, ds_min, ds_max: initial, smallest and largest arclength step in the scaled unknowns.
        dp_max: the largest step in ``parameters[free]`` (default: a hundredth of the span); the other
            parameter is scaled alike.
        max_steps: most continuation steps.
        box: stop where the curve leaves ``[lo0, hi0] x [lo1, hi1]`` (default: the span in
            ``parameters[free]``, unbounded in the other).
        max_period: stop where the period passes this (default 20 times the first period).
        backend: where the corrector's flow runs: "auto" (native on the CPU for single shooting, else XLA),
            "native" or "xla" (:mod:`.native_system`: the monodromy's derivatives and d/dp by central
            differences of the native flow, whose monodromy and d/dT are exact; XLA's ``jacfwd`` of ``jacfwd``
            is exact; the curves agree to the corrector's tolerance).

    Returns a :class:`CycleCurve`. Bad input raises :class:`.shooting.CycleError` (one line, before any compile).
    """
    spec = Shooting() if spec is None else spec
    if not isinstance(event, CycleEvent):
        raise CycleError(f"event must be a CycleEvent of continue_cycle, got {type(event).__name__}")
    if event.kind not in CURVE_KINDS:
        raise CycleError(f"only period_doubling, neimark_sacker and fold events can be continued, got {event.kind!r}")
    if not event.refined:
        raise CycleError(f"the {event.kind} event at {event.parameter:g} is not refined (its location did not converge)")
    if free not in (0, 1):
        raise CycleError(f"free must be 0 or 1, got {free!r}")
    try:
        parameters = tuple(parameters)
        if len(parameters) != 2 or parameters[0] == parameters[1]:
            raise CycleError(f"parameters must be two different names, got {parameters!r}")
        flds = (_field_of(args, parameters[0]), _field_of(args, parameters[1]))
        s0, s1 = _check_span(span)
    except CycleError:
        raise
    except ContinuationError as exc:
        raise CycleError(str(exc)) from None
    if max_steps < 1 or not (0 < ds_min <= ds <= ds_max):
        raise CycleError(f"need max_steps >= 1 and 0 < ds_min <= ds <= ds_max, got {max_steps}, {ds_min}, {ds}, {ds_max}")
    T0 = float(event.period)
    if not (np.isfinite(T0) and T0 > 0):
        raise CycleError(f"the event's period must be positive and finite, got {T0!r}")
    a = _as_arrays(args)
    pv = np.array([float(np.asarray(_get(a, fl))) for fl in flds])
    if not np.isclose(pv[free], s0, rtol=1e-9, atol=1e-12):
        raise CycleError(f"span starts at {s0:g} but {parameters[free]} = {pv[free]:g} in args")
    pe = float(event.parameter)
    if not np.any(np.isclose(pv, pe, rtol=1e-8, atol=1e-12)):
        raise CycleError(f"neither {parameters[0]} = {pv[0]:g} nor {parameters[1]} = {pv[1]:g} is the event's "
                         f"parameter {pe:g}: set the branch's parameter in args to event.parameter")
    if box is None:
        box = ((min(s0, s1), max(s0, s1)), (-np.inf, np.inf))
        if free == 1:
            box = box[::-1]
    box = tuple((float(min(b)), float(max(b))) for b in box)
    if not all(box[d][0] <= pv[d] <= box[d][1] for d in (0, 1)):
        raise CycleError(f"the start ({pv[0]:g}, {pv[1]:g}) lies outside the box {box}")
    ps = _pscale(s0, s1, ds_max, dp_max)
    kind = CURVE_KINDS[event.kind]
    n = int(np.asarray(event.state).shape[0])
    native_system.check_backend_name(backend)
    cv = _Curve(f, t, flds, a, kind, spec, n, pv, np.array([ps, ps]), backend)
    with traceable(f):
        z, ref, c = _start(cv, event, pv)
        # Polish at fixed parameters[free]: the event's location on its branch was a regula falsi iterate.
        e_free = np.zeros(cv.N)
        e_free[cv.m * n + 1 + free] = 1.0
        z, ok, _, DF, M, r = cv.correct(z, e_free, ref, c)
        if not ok:
            raise CycleError(f"the {event.kind} point at {event.parameter:g} does not converge on the extended "
                             f"system (residual {r:.2g}); locate it with continue_cycle at this spec")
        tau = np.linalg.svd(DF)[2][-1]
        if tau[cv.m * n + 1 + free] * (s1 - s0) < 0:
            tau = -tau
        return _trace(cv, z, tau, DF, M, r, c, parameters, box, ds, ds_min, ds_max, max_steps, max_period)


def _trace(cv: _Curve, z, tau, DF, M, r, c, parameters, box, ds, ds_min, ds_max, max_steps, max_period) -> CycleCurve:
    zs, Ms, res = [z], [M], [r]
    X, T_first, p, _ = cv.split(z)
    max_period = 20 * T_first if max_period is None else float(max_period)
    end, h = "max_steps", ds
    mn = cv.m * cv.n
    loop = _Loop(np.concatenate([z[mn + 1:mn + 3], [z[mn]]]), X[0])  # in (q1, q2, T) and the orbit
    while len(zs) < max_steps + 1:
        X, T, p, e = cv.split(zs[-1])
        ref = (X[0], cv.field(X[0], p))
        c = cv.normaliser(e)
        z1, ok, k, DF, M, r = cv.correct(zs[-1] + h * tau, tau, ref, c)
        if not ok:
            h *= 0.5
            if h < ds_min:
                end = "corrector failed"
                break
            continue
        tau = cv.tangent(DF, tau)
        zs.append(z1), Ms.append(M), res.append(r)
        X1, T1, p1, e1 = cv.split(z1)
        if not all(box[d][0] - 1e-12 <= p1[d] <= box[d][1] + 1e-12 for d in (0, 1)):
            end = "box"
            break
        if not T1 <= max_period:
            end = "period bound"
            break
        f1 = cv.field(X1[0], p1)
        if not np.linalg.norm(M @ f1 - f1) <= MAX_DEFECT * np.linalg.norm(f1):
            end = "inaccurate"
            break
        if np.max(np.abs(cv.field(X1[0], p1))) * T1 <= COLLAPSE_TOL * (1 + np.max(np.abs(X1[0]))):
            end = "equilibrium"
            break
        if cv.kind == "neimark_sacker":
            th = abs(float(e1[-1])) % (2 * np.pi)
            th = min(th, 2 * np.pi - th)
            if th < RESONANCE_ANGLE or th > np.pi - RESONANCE_ANGLE:
                end = "resonance 1:1" if th < RESONANCE_ANGLE else "resonance 1:2"
                break
        if loop.closes(np.concatenate([z1[mn + 1:mn + 3], [z1[mn]]]), float(np.linalg.norm((z1 - zs[-2])[:mn + 3])),
                       lambda: orbit_distance(cv.f, cv.t, cv.args_at(p1), X1[0], T1, cv.spec.steps, loop.x_first)):
            end = "closed"
            break
        h = min(ds_max, h * 1.5) if k <= 3 else (h * 0.7 if k >= 7 else h)
        h = max(h, ds_min)
    keep = len(zs) - 1 if end in ("period bound", "equilibrium", "inaccurate") or end.startswith("resonance") \
        else len(zs)
    zs, Ms, res = zs[:keep], Ms[:keep], res[:keep]
    parts = [cv.split(zz) for zz in zs]
    pts = np.array([pp[2] for pp in parts])
    states = np.array([pp[0][0] for pp in parts])
    periods = np.array([pp[1] for pp in parts])
    if cv.kind == "neimark_sacker":
        angles = np.array([abs(float(np.angle(np.exp(1j * pp[3][-1])))) for pp in parts])
    else:
        angles = np.full(len(parts), np.pi if cv.kind == "period_doubling" else 0.0)
    mus = np.array([floquet(MM, cv.field(s, pp))[0] for MM, s, pp in zip(Ms, states, pts)])
    return CycleCurve(cv.kind, tuple(parameters), pts, states, periods, angles, mus, np.asarray(res), end,
                      cv.spec.steps, cv.spec.segments)


def cycle_curve_points(curve: CycleCurve, value: float, axis: int = 0) -> np.ndarray:
    """The other parameter where the curve crosses ``parameters[axis] = value`` (linear interpolation), ascending.

    Arguments:
        curve: a :class:`CycleCurve` (or a curve dict of ``load_curves``).
        value: the value of ``parameters[axis]``.
        axis: 0 or 1.

    Returns:
        The crossings' values of the other parameter (empty where the curve does not reach ``value``).
    """
    P = np.asarray(curve["points"] if isinstance(curve, dict) else curve.points)
    x, y = P[:, axis], P[:, 1 - axis]
    out = []
    for i in range(len(P) - 1):
        if (x[i] - value) * (x[i + 1] - value) <= 0 and x[i] != x[i + 1]:
            s = (value - x[i]) / (x[i + 1] - x[i])
            out.append(float(y[i] + s * (y[i + 1] - y[i])))
    return np.unique(np.round(np.asarray(out, float), 14))
