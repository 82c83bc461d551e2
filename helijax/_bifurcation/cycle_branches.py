"""Continuation of cycles in one parameter: pseudo-arclength branches from a cycle, a Hopf point or a period doubling,
with their folds, period doublings and Neimark-Sacker points located (the numerics: :mod:`.shooting`).

Bifurcations of cycles along a branch (Kuznetsov, Sect. 5.3-5.4, 10.3) are sign changes of test
functions of the nontrivial multipliers ``mu_i``: ``prod(mu_i - 1)`` (fold of cycles: a multiplier
through +1), ``prod(mu_i + 1)`` (period doubling: through -1) and the bialternate
``prod_{i<j}(mu_i mu_j - 1)`` (Neimark-Sacker: a complex pair through ``|mu| = 1``; a real pair
with ``mu_i mu_j = 1`` is a neutral saddle and is not reported). Each is located by the Illinois
(regula falsi) method in the arclength of its bracketing step.

The corrector's flow: XLA's ``jax.jacfwd`` through RK4, or on the CPU (``backend="auto"``, single shooting)
the native variational flow (:mod:`.native_system`): the same iteration, the Jacobian in the states and the
period to rounding, its parameter column by central differences (about 1e-10 relative).
"""

from __future__ import annotations


import json
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Complex, Float, PyTree

from .continuation import (
    ContinuationError,
    Event,
    _as_arrays,
    _check_span,
    _field_of,
    _pscale,
    _save_groups,
    _set,
    field_at,
)
from .._lyapunov import traceable
from . import native_system
from .shooting import COLLAPSE_TOL, Cycle, CycleError, CycleStatus, Shooting, _flow, _start_segments, _system, find_cycle, floquet

# ---------------------------------------------------------------------------
# Continuation
# ---------------------------------------------------------------------------

class CycleEvent(eqx.Module):
    """A bifurcation of cycles on a :class:`CycleBranch`.

    ``kind``: ``"fold"`` (a nontrivial multiplier through +1 where the branch
    turns in the parameter: a fold of cycles), ``"branch_point"`` (through +1
    without a turn), ``"period_doubling"`` (a real multiplier through -1) or
    ``"neimark_sacker"`` (a complex pair through the unit circle; ``angle`` is
    its argument in (0, pi), the rotation number times 2 pi of the torus
    born there). ``bracket`` holds the parameter values of the two branch
    points whose test values ``test_values`` have opposite signs;
    ``refined`` is False where the location did not converge (the values are
    then the last iterate's).

    Attributes:
        kind: ``"fold"``, ``"branch_point"``, ``"period_doubling"`` or ``"neimark_sacker"`` (static).
        parameter: the parameter's value at the point.
        state: a point of the cycle there.
        period: the cycle's period.
        multipliers: its Floquet multipliers.
        angle: the argument of the crossing complex pair (Neimark-Sacker), else 0 or pi.
        bracket: the parameter values of the two branch points whose test values differ in sign.
        test_values: the test function's values there.
        index: the index on the branch of the point before the bracket.
        refined: whether the location converged.
    """

    kind: str = eqx.field(static=True)
    parameter: float
    state: Float[Array, " n"]
    period: float
    multipliers: Complex[Array, " n"]
    angle: float
    bracket: tuple[float, float]
    test_values: tuple[float, float]
    index: int  # the branch point before the bracket
    refined: bool

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "parameter": float(self.parameter), "state": np.asarray(self.state).tolist(),
                "period": float(self.period),
                "multipliers": [[float(m.real), float(m.imag)] for m in np.asarray(self.multipliers)],
                "angle": float(self.angle), "bracket": [float(b) for b in self.bracket],
                "test_values": [float(v) for v in self.test_values], "index": int(self.index),
                "refined": bool(self.refined)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CycleEvent:
        return cls(d["kind"], d["parameter"], np.asarray(d["state"]), d["period"],
                   np.asarray([complex(*m) for m in d["multipliers"]]), d["angle"], tuple(d["bracket"]),
                   tuple(d["test_values"]), d["index"], d["refined"])


class CycleBranch(eqx.Module):
    """A branch of cycles in one parameter, traced by pseudo-arclength.

    ``params[i]``, ``states[i]``, ``periods[i]`` is the i-th cycle (its
    state on the phase section), ``multipliers[i]`` its Floquet multipliers
    (trivial first, as in :class:`Cycle`), ``stable[i]`` whether every
    nontrivial one lies inside the unit circle, ``residual[i]`` the shooting
    residual. ``events`` in branch order. ``end`` says why the branch stops:
    ``"span"``, ``"max_steps"``, ``"corrector failed"``, ``"state bound"``,
    ``"period bound"`` (a homoclinic approach), ``"equilibrium"`` (the
    cycle shrank onto an equilibrium: a Hopf point) or ``"closed"`` (the
    branch came back to its first cycle: a closed branch, an isola or a
    period-doubling bubble, traced once; its last point is the first cycle
    again, possibly at another phase). ``steps`` (RK4 steps per period) and
    ``segments`` (shooting segments) are the discretisation every cycle of the
    branch was computed with.
    """

    parameter: str = eqx.field(static=True)
    params: Float[Array, " m"]
    states: Float[Array, "m n"]
    periods: Float[Array, " m"]
    multipliers: Complex[Array, "m n"]
    stable: Bool[Array, " m"]
    residual: Float[Array, " m"]
    events: tuple[CycleEvent, ...]
    end: str = eqx.field(static=True)
    steps: int = eqx.field(static=True)
    segments: int = eqx.field(static=True)

    def __len__(self) -> int:
        return int(np.asarray(self.params).shape[0])

    def cycle(self, i: int) -> Cycle:
        """The i-th cycle of the branch as a :class:`Cycle`."""
        mu = np.asarray(self.multipliers[i])
        return Cycle(np.asarray(self.states[i]), np.asarray(self.periods[i]), mu,
                     np.asarray(CycleStatus.CONVERGED, np.int32), np.asarray(self.residual[i]),
                     np.asarray(0, np.int32), np.asarray(abs(mu[0] - 1)), self.steps, self.segments)

    def describe(self) -> dict[str, Any]:
        return {"parameter": self.parameter, "n_points": len(self), "end": self.end,
                "params": np.asarray(self.params).tolist(), "periods": np.asarray(self.periods).tolist(),
                "stable": np.asarray(self.stable).tolist(), "events": [e.describe() for e in self.events]}


def fold_cycle_test(mu_nt: Complex[ArrayLike, "... k"]) -> np.ndarray:
    """``prod(mu_i - 1)`` over the nontrivial multipliers: changes sign where one crosses +1."""
    return np.prod(np.asarray(mu_nt) - 1.0, axis=-1).real


def period_doubling_test(mu_nt: Complex[ArrayLike, "... k"]) -> np.ndarray:
    """``prod(mu_i + 1)``: changes sign where a real multiplier crosses -1."""
    return np.prod(np.asarray(mu_nt) + 1.0, axis=-1).real


def neimark_sacker_test(mu_nt: Complex[ArrayLike, "... k"]) -> np.ndarray:
    """The bialternate ``prod_{i<j}(mu_i mu_j - 1)``: changes sign where a pair's product crosses 1."""
    mu = np.asarray(mu_nt)
    i, j = np.triu_indices(mu.shape[-1], 1)
    return np.prod(mu[..., i] * mu[..., j] - 1.0, axis=-1).real


def _complex_outside(mu_nt: np.ndarray) -> int:
    """How many multipliers of complex pairs lie outside the unit circle."""
    mu = np.asarray(mu_nt)
    cplx = np.abs(mu.imag) > 1e-9 * np.maximum(1.0, np.abs(mu))
    return int(np.sum(cplx & (np.abs(mu) > 1.0)))


class _Problem:
    """One continuation problem: the jitted corrector and its fixed settings (host side)."""

    def __init__(self, f, t, fld, args, n, spec: Shooting, p0, pscale, backend: str = "auto"):
        self.f, self.t, self.fld, self.args, self.n, self.spec = f, t, fld, args, n, spec
        self.p0, self.pscale = float(p0), float(pscale)
        self.m = spec.segments
        self.N = None if n is None else self.m * n + 2
        self.backend, self.native = backend, None  # decided at the first correction (it needs a state)

    def split(self, u):
        u = np.asarray(u)
        return u[:-2].reshape(self.m, self.n), float(u[-2]), self.p0 + self.pscale * float(u[-1])

    def join(self, X, T, p):
        return np.concatenate([np.asarray(X, float).reshape(-1), [T, (p - self.p0) / self.pscale]])

    def field(self, x, p):
        return np.asarray(field_at(self.f, self.t, (self.fld,), self.args, jnp.asarray(x), jnp.asarray([p], float)))

    def correct(self, u_pred, tau, x_ref, f_ref, max_iter=12):
        if self.native is None:
            X, T, p = self.split(u_pred)
            self.native = native_system.use_native(self.backend, self.spec, self.f, self.t, (self.fld,), self.args,
                                                   X[0], T, np.array([p]))
        if self.native:
            return self._correct_native(np.asarray(u_pred, float), np.asarray(tau, float), np.asarray(x_ref, float),
                                        np.asarray(f_ref, float), max_iter)
        out = _correct(self.f, self.t, self.fld, self.args, self.m, self.n, self.spec.steps // self.m,
                       jnp.asarray(u_pred), jnp.asarray(tau), jnp.asarray(x_ref), jnp.asarray(f_ref),
                       jnp.asarray(self.p0), jnp.asarray(self.pscale), jnp.asarray(self.spec.tol), int(max_iter))
        u, ok, k, A, M, r = (np.asarray(o) for o in out)
        return u, bool(ok), int(k), A, M, float(r)

    def _correct_native(self, u_pred, tau, x_ref, f_ref, max_iter):
        """:func:`_correct` on the native flow (:mod:`.native_system`): the same iteration and tests."""
        tol = self.spec.tol

        def evaluate(u):
            X, T, p = self.split(u)
            G, A, M = native_system.shooting(self.f, self.t, (self.fld,), self.args, X[0], T, np.array([p]),
                                             np.array([self.pscale]), x_ref, f_ref, self.spec.steps)
            A[:, -1] *= self.pscale
            return np.concatenate([G, [np.dot(tau, u - u_pred)]]), np.vstack([A, tau[None]]), (A, M)

        def small(H, u):
            return np.max(np.abs(H[:-2])) <= tol * (1 + np.max(np.abs(u[:-2])))

        u, H, (A, M), k = native_system.newton(
            evaluate, u_pred, max_iter,
            lambda H, u, du: small(H, u) and np.max(np.abs(du[:-2])) <= 1e-6 * (1 + np.max(np.abs(u[:-2]))))
        ok = small(H, u) and np.all(np.isfinite(H)) and abs(H[-1]) <= 1e-8 * (1 + np.max(np.abs(u)))
        return u, bool(ok), k, A, M, float(np.max(np.abs(H[:-2])))

    def tangent(self, A, tau_prev):
        """The unit null vector of the shooting Jacobian ``A`` (in the scaled unknowns), along ``tau_prev``."""
        B = np.vstack([A, tau_prev[None]])
        rhs = np.zeros(self.N)
        rhs[-1] = 1.0
        try:
            tau = np.linalg.solve(B, rhs)
        except np.linalg.LinAlgError:
            tau = np.linalg.svd(A)[2][-1]
            tau = tau * np.sign(np.dot(tau, tau_prev) or 1.0)
        return tau / np.linalg.norm(tau)

    def multipliers(self, M, u):
        X, T, p = self.split(u)
        mu, err = floquet(M, self.field(X[0], p))
        return mu, float(err)


@eqx.filter_jit
def _correct(f, t, fld, args, m, n, n_seg, u_pred, tau, x_ref, f_ref, p0, pscale, tol, max_iter):
    """Newton on ``(G(X, T, p), tau . (u - u_pred)) = 0`` in the scaled unknowns ``u = (X, T, (p - p0) / pscale)``."""
    def evaluate(u):
        X, T, q = u[:-2].reshape(m, n), u[-2], u[-1]
        G, A, M, _ = _system(f, t, fld, args, X, T, p0 + pscale * q, x_ref, f_ref, n_seg)
        A = A.at[:, -1].multiply(pscale)
        H = jnp.concatenate([G, jnp.dot(tau, u - u_pred)[None]])
        return H, A, M

    def small(H, u):
        return jnp.max(jnp.abs(H[:-2])) <= tol * (1 + jnp.max(jnp.abs(u[:-2])))

    def cond(c):
        k, u, H, A, M, stop = c
        return (k < max_iter) & ~stop

    def body(c):
        k, u, H, A, M, _ = c
        du = jnp.linalg.solve(jnp.vstack([A, tau[None]]), -H)
        u1 = u + du
        H1, A1, M1 = evaluate(u1)
        bad = ~jnp.all(jnp.isfinite(H1))
        return k + 1, u1, H1, A1, M1, bad | (small(H1, u1) & (jnp.max(jnp.abs(du[:-2])) <= 1e-6 * (1 + jnp.max(jnp.abs(u1[:-2])))))

    H0, A0, M0 = evaluate(u_pred)
    k, u, H, A, M, _ = jax.lax.while_loop(cond, body, (jnp.asarray(0), u_pred, H0, A0, M0, jnp.asarray(False)))
    ok = small(H, u) & jnp.all(jnp.isfinite(H)) & (jnp.abs(H[-1]) <= 1e-8 * (1 + jnp.max(jnp.abs(u))))
    return u, ok, k, A, M, jnp.max(jnp.abs(H[:-2]))


def _hopf_start(prob: _Problem, event: Event, amplitude: float | None):
    """The first small cycle of a Hopf point: ``x0 + h Re(q e^{i w t})``, T = 2 pi / w, and its tangent.

    At a Hopf point ``J q = i w q``; the cycle born there is, to first
    order in its amplitude ``h``, the linear oscillation in the plane of
    ``(Re q, Im q)`` (Kuznetsov, Sect. 3.4-3.5), and the branch of cycles
    leaves the point along ``Re q`` at fixed parameter.
    """
    x0, p = np.asarray(event.state, float), float(event.parameter)
    J = np.asarray(jax.jacfwd(lambda y: prob.f(prob.t, y, _set(prob.args, prob.fld, jnp.asarray(p))))(jnp.asarray(x0)))
    ev, V = np.linalg.eig(J)
    k = int(np.argmin(np.abs(ev - 1j * abs(event.frequency))))
    w = abs(float(ev[k].imag))
    if not w > 0:
        raise CycleError(f"the Hopf point at {p:g} has no complex pair (eigenvalues {ev.tolist()})")
    q = V[:, k] if ev[k].imag > 0 else np.conj(V[:, k])
    # The eigenvector's phase is free: turn it so that Re q is as long as it can be (the start point
    # x0 + h Re q then lies a full amplitude h from the equilibrium), and scale it so that |Re q| = 1.
    q = q * np.exp(-0.5j * np.angle(np.dot(q, q)))
    q = q / np.linalg.norm(q.real)
    h = 1e-2 * max(1.0, float(np.max(np.abs(x0)))) if amplitude is None else float(amplitude)
    T = 2 * np.pi / w
    ts = np.arange(prob.m) * T / prob.m
    X = x0[None] + h * (np.outer(np.cos(w * ts), q.real) - np.outer(np.sin(w * ts), q.imag))
    u = prob.join(X, T, p)
    tau = np.zeros(prob.N)
    tau[:prob.m * prob.n] = (np.outer(np.cos(w * ts), q.real) - np.outer(np.sin(w * ts), q.imag)).reshape(-1)
    return u, tau / np.linalg.norm(tau)


def _pd_start(prob: _Problem, event: CycleEvent, amplitude: float | None):
    """The first doubled cycle of a period-doubling point: ``x* + h w`` with ``(M + I) w = 0``, period ``2 T*``.

    At the PD point the doubled branch crosses the twice-traversed cycle;
    it leaves along the critical eigenvector ``w`` at fixed parameter
    (a pitchfork of the second-iterate Poincaré map, Kuznetsov Sect. 4.4).
    """
    x0, T0, p = np.asarray(event.state, float), float(event.period), float(event.parameter)
    a = _set(prob.args, prob.fld, jnp.asarray(p))
    n_seg = prob.spec.steps // prob.m
    M = np.asarray(jax.jacfwd(lambda y: _flow(prob.f, prob.t, a, y, T0, prob.spec.steps))(jnp.asarray(x0)))
    w = np.linalg.svd(M + np.eye(prob.n))[2][-1]
    fx = prob.field(x0, p)
    w = w - np.dot(w, fx) / np.dot(fx, fx) * fx  # on the section: the phase condition holds to first order
    w = w / np.linalg.norm(w)
    h = 1e-2 * max(1.0, float(np.max(np.abs(x0)))) if amplitude is None else float(amplitude)
    x1 = x0 + h * w
    X = np.asarray(_start_segments(prob.f, prob.t, a, jnp.asarray(x1), 2 * T0, prob.m, n_seg))
    u = prob.join(X, 2 * T0, p)
    tau = np.zeros(prob.N)
    tau[:prob.n] = w
    return u, tau


def continue_cycle(
    f: Callable,
    start: Cycle | Event | CycleEvent,
    args: PyTree,
    parameter: str,
    span: tuple[float, float],
    *,
    t: float = 0.0,
    spec: Shooting | None = None,
    ds: float = 1e-2,
    ds_min: float = 1e-7,
    ds_max: float = 0.1,
    dp_max: float | None = None,
    max_steps: int = 400,
    amplitude: float | None = None,
    max_norm: float = 1e4,
    max_period: float | None = None,
    events: bool = True,
    backend: str = "auto",
) -> CycleBranch:
    """Continue a cycle of ``f(t, y, args)`` in ``args[parameter]``: pseudo-arclength on (states, period, parameter).

    The start is one of:

    * a :class:`Cycle` found at ``parameter = span[0]`` (it is polished
      there first); the branch heads toward ``span[1]``;
    * a Hopf event of :func:`continue_equilibrium` (``Event`` with kind
      ``"hopf"``): the branch starts from the small cycle
      ``x0 + h Re(q e^{i w t})`` of the Hopf eigenvector ``q`` and grows in
      amplitude, to whichever side of the Hopf point the cycles exist;
    * a ``"period_doubling"`` :class:`CycleEvent`: branch switching onto the
      doubled cycle, from ``x* + h w`` with ``(M + I) w = 0`` and period ``2 T*``.

    Along the branch, folds of cycles, period doublings and Neimark-Sacker
    points are detected from the nontrivial multipliers and located (see the
    module's docstring). The branch stops where the parameter leaves
    ``[min(span), max(span)]``.

    Arguments:
        f: the (autonomous) vector field ``f(t, y, args)``.
        start: a Cycle, a Hopf Event or a period-doubling CycleEvent (see above).
        args: the parameters (the continued one is set from the start).
        parameter: the continued parameter's name (a Table 1 name for ``HeliParams``).
        span: ``(start, end)`` of the parameter.
        t: the time at which the field is evaluated.
        spec: the :class:`Shooting` discretisation (``steps``, ``segments``, ``tol``).
        ds, ds_min, ds_max: initial, smallest and largest arclength step in (states, T, q), q = p / (dp_max / ds_max).
        dp_max: the largest step in the parameter (default: a hundredth of the span).
        max_steps: most continuation steps.
        amplitude: the size ``h`` of the first cycle from a Hopf or PD point (default 1e-2 max(1, |x|)).
        max_norm: stop where the state's norm passes this.
        max_period: stop where the period passes this (default 20 times the first period).
        events: detect and locate the bifurcations.
        backend: where the corrector's flow runs: "auto" (native on the CPU for single shooting, else XLA),
            "native" or "xla" (:mod:`.native_system`; the two agree to the corrector's tolerance).

    Returns a :class:`CycleBranch`. Bad input raises :class:`CycleError` (a ValueError).
    """
    spec = Shooting() if spec is None else spec
    try:
        fld = _field_of(args, parameter)
        p0, p1 = _check_span(span)
    except CycleError:
        raise
    except ContinuationError as exc:
        raise CycleError(str(exc)) from None
    if max_steps < 1 or not (0 < ds_min <= ds <= ds_max):
        raise CycleError(f"need max_steps >= 1 and 0 < ds_min <= ds <= ds_max, got {max_steps}, {ds_min}, {ds}, {ds_max}")
    a = _as_arrays(args)
    if isinstance(start, Event):
        if start.kind != "hopf":
            raise CycleError(f"a cycle branch starts from a Hopf event, got a {start.kind!r} event")
        p_first = float(start.parameter)
    elif isinstance(start, CycleEvent):
        if start.kind != "period_doubling":
            raise CycleError(f"branch switching needs a period_doubling event, got {start.kind!r}")
        p_first = float(start.parameter)
    elif isinstance(start, Cycle):
        if np.ndim(start.period) != 0:
            raise CycleError("start must be one cycle, not a batch (take one lane: jax.tree_util.tree_map(lambda v: v[i], c))")
        if int(start.status) not in (CycleStatus.CONVERGED, CycleStatus.INACCURATE):
            raise CycleError(f"start cycle did not converge (status {CycleStatus.describe(start.status)})")
        p_first = p0
    else:
        raise CycleError(f"start must be a Cycle, a Hopf Event or a period_doubling CycleEvent, got {type(start).__name__}")
    pscale = _pscale(p0, p1, ds_max, dp_max)
    lo, hi = min(p0, p1), max(p0, p1)
    native_system.check_backend_name(backend)
    prob = _Problem(f, t, fld, a, None, spec, p_first, pscale, backend)

    with traceable(f):
        if isinstance(start, Cycle):
            x = np.asarray(start.state, float)
            prob.n = x.shape[0]
            prob.N = prob.m * prob.n + 2
            ap = _set(a, fld, jnp.asarray(p0))
            c = find_cycle(f, x, ap, period_guess=float(start.period), t=t, spec=spec)
            if not c.converged:
                raise CycleError(f"start cycle does not converge at {parameter} = {p0:g} "
                                 f"(status {CycleStatus.describe(c.status)}); find it there with find_cycle")
            X = np.asarray(_start_segments(f, t, ap, jnp.asarray(c.state), jnp.asarray(c.period), prob.m,
                                           spec.steps // prob.m))
            u = prob.join(X, float(c.period), p0)
            e = np.zeros(prob.N)
            e[-1] = np.sign(p1 - p0)
            # The initial tangent: the null vector of the shooting Jacobian, heading toward span[1].
            u, _, _, A, _, _ = prob.correct(u, e, X[0], prob.field(X[0], p0))
            tau = prob.tangent(A, e)
            if tau[-1] * (p1 - p0) < 0:
                tau = -tau
            u_first, tau_first = u, tau
        else:
            prob.n = np.asarray(start.state).shape[0]
            prob.N = prob.m * prob.n + 2
            if isinstance(start, Event):
                u_pred, tau0 = _hopf_start(prob, start, amplitude)
            else:
                u_pred, tau0 = _pd_start(prob, start, amplitude)
            X, _, pp = prob.split(u_pred)
            u_first, first_ok, _, A, _, _ = prob.correct(u_pred, tau0, X[0], prob.field(X[0], pp))
            if not first_ok:
                raise CycleError(f"the first cycle from the {getattr(start, 'kind', 'start')} point at "
                                 f"{parameter} = {p_first:g} did not converge (try another amplitude)")
            tau_first = prob.tangent(A, tau0)
        return _trace(prob, u_first, tau_first, parameter, (lo, hi), ds, ds_min, ds_max, max_steps, max_norm,
                      max_period, events)


def _trace(prob: _Problem, u, tau, parameter, box, ds, ds_min, ds_max, max_steps, max_norm, max_period,
           events) -> CycleBranch:
    lo, hi = box
    us, taus, Ms, res, dss, refs = [], [], [], [], [], []
    # The first point again with itself as phase reference: its monodromy and residual.
    X, T, p = prob.split(u)
    u, ok, _, A, M, r = prob.correct(u, tau, X[0], prob.field(X[0], p))
    T_first = prob.split(u)[1]
    max_period = 20 * T_first if max_period is None else float(max_period)
    us.append(u), taus.append(tau), Ms.append(M), res.append(r)
    end = "max_steps"
    h = ds
    loop = _Loop(np.asarray(u[-2:])[::-1], prob.split(u)[0][0])
    while len(us) < max_steps + 1:
        X, T, p = prob.split(us[-1])
        x_ref, f_ref = X[0], prob.field(X[0], p)
        u1, ok, k, A, M, r = prob.correct(us[-1] + h * taus[-1], taus[-1], x_ref, f_ref)
        if not ok:
            h *= 0.5
            if h < ds_min:
                end = "corrector failed"
                break
            continue
        tau1 = prob.tangent(A, taus[-1])
        dss.append(h), refs.append((x_ref, f_ref))
        us.append(u1), taus.append(tau1), Ms.append(M), res.append(r)
        X1, T1, p1 = prob.split(u1)
        if not (lo - 1e-12 <= p1 <= hi + 1e-12):
            end = "span"
            break
        if not np.linalg.norm(X1[0]) <= max_norm:
            end = "state bound"
            break
        if not T1 <= max_period:
            end = "period bound"
            break
        if np.max(np.abs(prob.field(X1[0], p1))) * T1 <= COLLAPSE_TOL * (1 + np.max(np.abs(X1[0]))):
            end = "equilibrium"
            break
        if loop.closes(np.asarray(u1[-2:])[::-1], float(np.linalg.norm(u1 - us[-2])),
                       lambda: orbit_distance(prob.f, prob.t, _set(prob.args, prob.fld, jnp.asarray(p1)),
                                              X1[0], T1, prob.spec.steps, loop.x_first)):
            end = "closed"
            break
        h = min(ds_max, h * 1.5) if k <= 3 else (h * 0.7 if k >= 7 else h)
        h = max(h, ds_min)
    # The last point outside the span (or past a bound) is dropped, as in the equilibrium branches.
    keep = len(us) if end in ("max_steps", "corrector failed", "closed") else len(us) - 1
    us, taus, Ms, res = us[:keep], taus[:keep], Ms[:keep], res[:keep]
    mus = []
    for uu, MM in zip(us, Ms):
        mus.append(prob.multipliers(MM, uu)[0])
    mus = np.asarray(mus)
    split = [prob.split(uu) for uu in us]
    params = np.array([s[2] for s in split])
    states = np.array([s[0][0] for s in split])
    periods = np.array([s[1] for s in split])
    with np.errstate(invalid="ignore"):
        stable = np.all(np.abs(mus[:, 1:]) < 1.0, axis=1)
    evs = tuple(_events(prob, us, taus, dss, refs, mus)) if events and len(us) > 1 else ()
    return CycleBranch(parameter, params, states, periods, mus, stable, np.asarray(res), evs, end,
                       prob.spec.steps, prob.spec.segments)


class _Loop:
    """Whether a branch or curve has come back to its first cycle (host side, one per trace).

    Cheap test first: the step's chord in the scaled (parameters, period) passes within a fifth of its
    length of the first point's, after the trace has gone ten chords; then the orbit: the first cycle's
    state lies within two chords of the current cycle's orbit (any phase: a period-doubled cycle comes
    back as the same orbit shifted by half its period).
    """

    def __init__(self, first: np.ndarray, x_first: np.ndarray):
        self.first, self.x_first = np.asarray(first, float), np.asarray(x_first, float)
        self.prev, self.travelled = self.first, 0.0

    def closes(self, here: np.ndarray, chord: float, distance: Callable[[], float]) -> bool:
        prev, self.prev = self.prev, np.asarray(here, float)
        step = float(np.linalg.norm(self.prev - prev))
        self.travelled += step
        if not (self.travelled > 10 * step and _passes(self.first, prev, self.prev)):
            return False
        return distance() <= 2 * chord + 1e-6 * (1 + float(np.max(np.abs(self.x_first))))


def _passes(target: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the segment a-b passes within a fifth of its length of ``target``."""
    d = b - a
    L2 = float(np.dot(d, d))
    if not L2 > 0:
        return False
    s = float(np.clip(np.dot(target - a, d) / L2, 0.0, 1.0))
    return float(np.linalg.norm(a + s * d - target)) <= 0.2 * np.sqrt(L2)


@eqx.filter_jit
def _orbit(f, t, args, x, T, steps):
    return _start_segments(f, t, args, x, T, steps, 1)


def orbit_distance(f: Callable, t: float, args: PyTree, x: Float[ArrayLike, " n"], T: float, steps: int,
                   y: Float[ArrayLike, " n"]) -> float:
    """The distance from ``y`` to the cycle through ``x`` of period ``T`` (its ``steps`` RK4 points joined by chords)."""
    P = np.asarray(_orbit(f, t, args, jnp.asarray(x, float), jnp.asarray(T, float), int(steps)))
    A, B = P, np.roll(P, -1, axis=0)
    d = B - A
    y = np.asarray(y, float)
    s = np.clip(np.einsum("ij,ij->i", y - A, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
    return float(np.min(np.linalg.norm(A + s[:, None] * d - y, axis=1)))


def _events(prob: _Problem, us, taus, dss, refs, mus) -> list[CycleEvent]:
    out: list[CycleEvent] = []
    nt = mus[:, 1:]
    tests = {"fold": fold_cycle_test(nt), "period_doubling": period_doubling_test(nt),
             "neimark_sacker": neimark_sacker_test(nt)}
    for i in range(len(us) - 1):
        for kind, th in tests.items():
            if not th[i] * th[i + 1] < 0:
                continue
            if kind == "neimark_sacker" and _complex_outside(nt[i]) == _complex_outside(nt[i + 1]):
                continue  # a real pair with mu_i mu_j = 1: a neutral saddle, not a torus
            ev = _locate(prob, kind, us[i], taus[i], dss[i], refs[i], th[i], th[i + 1])
            u, mu, ok = ev
            X, T, p = prob.split(u)
            if kind == "fold":
                turn = taus[i][-1] * taus[i + 1][-1] <= 0
                kind = "fold" if turn else "branch_point"
                angle = 0.0
            elif kind == "period_doubling":
                angle = float(np.pi)
            else:
                m1 = mu[1:]
                cp = m1[np.abs(m1.imag) > 1e-9]
                angle = float(np.abs(np.angle(cp[np.argmin(np.abs(np.abs(cp) - 1.0))]))) if cp.size else float("nan")
            pa, pb = prob.split(us[i])[2], prob.split(us[i + 1])[2]
            out.append(CycleEvent(kind, float(p), np.asarray(X[0]), float(T), mu, angle, (pa, pb),
                                  (float(th[i]), float(th[i + 1])), i, bool(ok)))
    return out


def _locate(prob: _Problem, kind, u0, tau0, ds, ref, g0, g1, max_iter=40):
    """The zero of a test function in the arclength ``s`` of one step: Illinois regula falsi on [0, ds].

    Every trial point is corrected from ``u0 + s tau0`` with the step's own
    phase reference, so ``s = ds`` gives back the branch point after the bracket.
    """
    test = {"fold": fold_cycle_test, "period_doubling": period_doubling_test,
            "neimark_sacker": neimark_sacker_test}[kind]
    a, b, ga, gb = 0.0, float(ds), float(g0), float(g1)
    u, mu, ok, s_prev = u0, None, False, None
    for _ in range(max_iter):
        s = b - gb * (b - a) / (gb - ga)
        if not (min(a, b) < s < max(a, b)):
            s = 0.5 * (a + b)
        uc, conv, _, _, M, _ = prob.correct(u0 + s * tau0, tau0, ref[0], ref[1])
        if not conv:
            break
        u = uc
        mu, _ = prob.multipliers(M, u)
        g = float(test(mu[1:]))
        if g * gb < 0:
            a, ga = b, gb
        else:
            ga *= 0.5  # Illinois: the end kept twice has its value halved, so the bracket shrinks from both sides
        b, gb = s, g
        if g == 0.0 or abs(b - a) <= 1e-10 * ds or (s_prev is not None and abs(s - s_prev) <= 1e-12 * ds):
            ok = True
            break
        s_prev = s
    if mu is None:
        mu = np.full(prob.n, np.nan + 0j)
    return u, mu, ok


# ---------------------------------------------------------------------------
# HDF5
# ---------------------------------------------------------------------------

CYCLE_BRANCHES_FORMAT = "helijax-cycle-branches-1"


def save_cycle_branches(path: str, branches: Sequence[CycleBranch], attrs: dict | None = None) -> None:
    """Write cycle branches to an HDF5 file: one group per branch, its events as JSON text (no pickle).

    Arguments:
        path: the HDF5 file to write.
        branches: the branches, e.g. from :func:`continue_cycle`.
        attrs: extra root attributes (text or numbers).
    """
    _save_groups(path, CYCLE_BRANCHES_FORMAT, "branch", branches,
                 ("params", "states", "periods", "multipliers", "stable", "residual"),
                 lambda b: {"parameter": b.parameter, "end": b.end, "steps": b.steps, "segments": b.segments,
                            "events_json": json.dumps([e.describe() for e in b.events])}, attrs)


def load_cycle_branches(path: str) -> list[CycleBranch]:
    """The branches of a file written by :func:`save_cycle_branches`.

    Arguments:
        path: the file.

    Returns:
        The ``CycleBranch`` objects, in the order they were saved.
    """
    import h5py

    with h5py.File(path, "r") as h:
        if h.attrs.get("helijax_format") != CYCLE_BRANCHES_FORMAT:
            raise CycleError(f"{path} is not a helijax cycle-branches file (helijax_format "
                             f"{h.attrs.get('helijax_format')!r})")
        out = []
        for _, g in sorted(h.items()):
            evs = tuple(CycleEvent.from_dict(d) for d in json.loads(g.attrs["events_json"]))
            out.append(CycleBranch(str(g.attrs["parameter"]), *(g[n][()] for n in
                                   ("params", "states", "periods", "multipliers", "stable", "residual")),
                                   evs, str(g.attrs["end"]), int(g.attrs["steps"]), int(g.attrs["segments"])))
        return out
