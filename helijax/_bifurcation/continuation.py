"""Continuation of equilibria in one parameter, fold and Hopf points, and their curves in two.

The predictor-corrector is jaxcont's pseudo-arclength engine
(``jaxcont.core.scan_continuation.pseudo_arclength_scan``: bordered Newton on
``(f(u, p) = 0, tangent . (u - u_pred, p - p_pred) = 0)``, which passes
folds), and its extended systems locate fold and Hopf points and continue
them in a second parameter. The rest is helijax's own, so that every event
can be checked independently of the library that found it:

* every accepted point is polished by two Newton steps at fixed parameter,
  so ``max|f| < 1e-10`` holds along the stored branch;
* events are detected with helijax's test functions, evaluated from the
  eigenvalues of ``jax.jacfwd`` Jacobians: ``det J`` for folds (a real
  eigenvalue crosses 0) and the bialternate product ``prod_{i<j}(l_i + l_j)``
  for Hopf points (a complex pair crosses the imaginary axis; a real pair
  ``l, -l`` is a neutral saddle and is not reported). Each event carries the
  two branch points whose test values bracket it;
* a refined event is accepted only if it lies within one chord of its
  bracket's midpoint in (y, p); otherwise the bracket's secant estimate is
  kept and ``refined`` is False;
* the first Lyapunov coefficient is Kuznetsov's formula (Elements of Applied
  Bifurcation Theory, 3rd ed., Eq. 3.20) in real arithmetic, with
  ``<q, q> = 1`` and ``<p, q> = 1``: ``l1 < 0`` supercritical (a stable
  cycle is born), ``l1 > 0`` subcritical.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, PyTree

from .._errors import HelijaxError
from .._model import EXTRA_DEFAULTS, TABLE1, HeliParams, did_you_mean

#: A start is accepted as an equilibrium when max|f(y0)| is below this; it is
#: then polished by Newton before the continuation starts.
START_TOL = 1e-6
#: Along a stored branch every state satisfies max|f| below this.
BRANCH_TOL = 1e-10

_THRUST_FIELDS = {"T_m": ("T_m", "thrust_main", "main_rule"), "u_m": ("u_m", "thrust_main", "main_rule"),
                  "T_t": ("T_t", "thrust_tail", "tail_rule"), "u_t": ("u_t", "thrust_tail", "tail_rule")}


class ContinuationError(HelijaxError, ValueError):
    """Bad input to a continuation: one line naming the culprit."""


# ---------------------------------------------------------------------------
# Parameters by name
# ---------------------------------------------------------------------------

def _field_of(args: PyTree, parameter: str) -> str:
    """The attribute or key of ``args`` that ``parameter`` names, or a ContinuationError."""
    if isinstance(args, HeliParams):
        if parameter in TABLE1 or parameter in EXTRA_DEFAULTS:
            return parameter
        if parameter in _THRUST_FIELDS:
            rule_value, fld, rule = _THRUST_FIELDS[parameter]
            if getattr(args, rule) == rule_value:
                return fld
            raise ContinuationError(f"parameter {parameter!r} is not free here: these HeliParams set the thrust "
                                    f"by the rule {getattr(args, rule)!r}; build them with {parameter}=...")
        names = tuple(TABLE1) + tuple(EXTRA_DEFAULTS) + tuple(_THRUST_FIELDS)
        raise ContinuationError(f"unknown parameter {parameter!r}{did_you_mean(parameter, names)}")
    if isinstance(args, dict):
        if parameter not in args:
            raise ContinuationError(f"unknown parameter {parameter!r}{did_you_mean(parameter, list(args))}")
        return parameter
    if dataclasses.is_dataclass(args) or isinstance(args, eqx.Module):
        names = [f.name for f in dataclasses.fields(args)]
        if parameter not in names:
            raise ContinuationError(f"unknown parameter {parameter!r}{did_you_mean(parameter, names)}")
        return parameter
    raise ContinuationError(f"args must be HeliParams, a dict or a dataclass to name parameter {parameter!r}, "
                            f"got {type(args).__name__}")


def _get(args: PyTree, fld: str):
    return args[fld] if isinstance(args, dict) else getattr(args, fld)


def _set(args: PyTree, fld: str, value):
    if isinstance(args, dict):
        return {**args, fld: value}
    return eqx.tree_at(lambda a: getattr(a, fld), args, value)


@eqx.filter_jit
def field_at(f, t, flds: tuple[str, ...], args, x, p):
    """``f(t, x, args)`` with ``args``' fields ``flds`` set to ``p`` (jitted: the continuations call it at every
    point, and an eager evaluation of the helicopter's field costs about 7 ms)."""
    for fl, v in zip(flds, p):
        args = _set(args, fl, v)
    return f(t, x, args)


def _as_arrays(args: PyTree) -> PyTree:
    """Numeric leaves as float64 arrays, so one compiled program serves every parameter value."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, float) if isinstance(x, (int, float)) else x, args)


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------

class Event(eqx.Module):
    """A fold or Hopf point on a branch.

    ``kind`` is ``"fold"`` (a real eigenvalue crosses 0 and the branch turns
    in the parameter), ``"branch_point"`` (det J changes sign without a turn)
    or ``"hopf"``. ``coefficient`` is the first Lyapunov coefficient l1 at a
    Hopf point and the quadratic normal-form coefficient ``a = <w, B(v, v)>/2``
    at a fold, oriented by ``w . f_p > 0``: ``a < 0`` means the two equilibria
    meeting there exist for parameters above the fold, ``a > 0`` below (NaN
    for a branch point). ``bracket`` holds the parameter values
    of the two branch points whose test values ``test_values`` have opposite
    signs; ``refined`` is False where the extended-system Newton failed or
    converged farther than one chord from the bracket, and ``parameter`` is then the secant estimate.

    Attributes:
        kind: ``"fold"``, ``"branch_point"`` or ``"hopf"`` (static).
        parameter: the parameter's value at the point.
        state: the equilibrium there.
        coefficient: l1 at a Hopf point, the fold's normal-form coefficient ``a``, NaN at a branch point.
        frequency: ``omega_0`` at a Hopf point (the imaginary part of the crossing pair), 0 at a fold.
        bracket: the parameter values of the two branch points whose test values differ in sign.
        test_values: the test function's values there.
        index: the index on the branch of the point before the bracket.
        refined: whether the extended-system Newton located the point.
    """

    kind: str = eqx.field(static=True)
    parameter: float
    state: Float[Array, " n"]
    coefficient: float
    frequency: float  # omega_0 at a Hopf point, 0 at a fold
    bracket: tuple[float, float]
    test_values: tuple[float, float]
    index: int  # the branch point before the bracket
    refined: bool

    @property
    def criticality(self) -> str:
        """'subcritical' (l1 > 0) or 'supercritical' (l1 < 0) at a Hopf point; '' otherwise."""
        if self.kind != "hopf" or not np.isfinite(self.coefficient):
            return ""
        return "subcritical" if self.coefficient > 0 else "supercritical"

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "parameter": float(self.parameter), "state": np.asarray(self.state).tolist(),
                "coefficient": float(self.coefficient), "frequency": float(self.frequency),
                "criticality": self.criticality, "bracket": [float(b) for b in self.bracket],
                "test_values": [float(v) for v in self.test_values], "refined": bool(self.refined)}


class Branch(eqx.Module):
    """A branch of equilibria ``f(t, y, args[parameter] = p) = 0`` traced by pseudo-arclength.

    ``params[i]``, ``states[i]`` is the i-th point; ``eigenvalues[i]`` its
    Jacobian eigenvalues (descending real part), ``stable[i]`` whether all lie
    in the open left half-plane, ``residual[i]`` the max-norm of ``f`` there
    after correction. ``events`` in branch order; ``end`` says why
    the branch stops (``"span"``: left the parameter span, ``"max_steps"``,
    ``"state bound"``: |y| passed ``max_norm``, ``"corrector failed"``).
    """

    parameter: str = eqx.field(static=True)
    params: Float[Array, " m"]
    states: Float[Array, "m n"]
    eigenvalues: Complex[Array, "m n"]
    stable: Bool[Array, " m"]
    residual: Float[Array, " m"]
    events: tuple[Event, ...]
    end: str = eqx.field(static=True)

    def __len__(self) -> int:
        return int(self.params.shape[0])

    def stability_interval(self) -> tuple[float, float] | None:
        """The parameter range of the stable run containing the branch's first point, or None."""
        st = np.asarray(self.stable)
        if not st.size or not st[0]:
            return None
        k = int(np.argmin(st)) if not st.all() else st.size
        p = np.asarray(self.params[:k])
        return float(p.min()), float(p.max())

    def describe(self) -> dict[str, Any]:
        return {"parameter": self.parameter, "n_points": len(self), "end": self.end,
                "params": np.asarray(self.params).tolist(), "stable": np.asarray(self.stable).tolist(),
                "max_residual": float(np.max(np.asarray(self.residual))) if len(self) else None,
                "events": [e.describe() for e in self.events]}


# ---------------------------------------------------------------------------
# Compiled kernels (one per f and parameter name; args values are traced)
# ---------------------------------------------------------------------------

def _rhs(f, t, fld, args):
    return lambda u, p: f(t, u, _set(args, fld, p))


def _polish(g, u):
    def step(u, _):
        J = jax.jacfwd(g)(u)
        du = jnp.linalg.solve(J, g(u))
        return jnp.where(jnp.all(jnp.isfinite(du)), u - du, u), None

    return jax.lax.scan(step, u, None, length=2)[0]


@eqx.filter_jit
def _scan(f, t, fld, args, y0, p0, p1, pscale, ds, ds_max, tol, max_steps, max_iter):
    from jaxcont.core.scan_continuation import pseudo_arclength_scan
    from jaxcont.solvers.protocols import Dense

    rhs = _rhs(f, t, fld, args)
    # Continue in q = (p - p0) / pscale: an arclength step <= ds_max then moves p by <= ds_max * pscale =
    # dp_max, however little y changes (unscaled, a branch with a flat y leaps over its events).
    g = lambda u, q: rhs(u, p0 + pscale * q)
    res = pseudo_arclength_scan(g, y0, jnp.zeros_like(p0), (p1 - p0) / pscale, ds, ds * 1e-4, ds_max, tol,
                                max_steps, max_iter, Dense(), jnp.asarray(True))
    params = p0 + pscale * res.params

    def point(u, p):
        g = lambda v: rhs(v, p)
        u = _polish(g, u)
        return u, jnp.max(jnp.abs(g(u))), jax.jacfwd(g)(u)

    u, r, J = jax.vmap(point)(res.states, params)
    return params, u, res.tangents[:, -1], r, J, res.n_valid


@eqx.filter_jit
def _newton_start(f, t, fld, args, y0, p0):
    g = lambda v: _rhs(f, t, fld, args)(v, p0)
    u = _polish(g, _polish(g, y0))
    return u, jnp.max(jnp.abs(g(u)))


@eqx.filter_jit
def _fold_refine(f, t, fld, args, u, p):
    from jaxcont.bifurcations.fold_normal_form import fold_coefficient
    from jaxcont.bifurcations.fold_solve import fold_point

    f3 = lambda uu, pp, a: _rhs(f, t, fld, a)(uu, pp)
    u, p, v, ok = fold_point(f3, u, p, args, tol=1e-11, max_iter=40)
    a = fold_coefficient(f3, u, p, v, args)  # <w, B(v, v)>/2 with w f_u = 0, w . v = 1
    # Orient (v, w) by w . f_p > 0, so that the sign of a says on which side the two equilibria exist:
    # near the fold, w . y' = (w . f_p) (p - p*) + a x^2 + ..., hence a < 0: they exist for p > p*.
    J = jax.jacfwd(lambda uu: f3(uu, p, args))(u)
    fp = jax.jacfwd(lambda pp: f3(u, pp, args))(p)
    w = jnp.linalg.svd(J)[0][:, -1]
    w = w / jnp.dot(w, v)
    return u, p, a * jnp.sign(jnp.dot(w, fp)), ok


@eqx.filter_jit
def _hopf_refine(f, t, fld, args, u, p):
    from jaxcont.bifurcations.hopf_normal_form import hopf_point

    f3 = lambda uu, pp, a: _rhs(f, t, fld, a)(uu, pp)
    u, p, _, _, omega, ok = hopf_point(f3, u, p, args, tol=1e-11, max_iter=40)
    return u, p, omega, ok


def lyapunov_coefficient(g: Callable, u: Float[Array, " n"]) -> tuple[float, float]:
    """First Lyapunov coefficient l1 and frequency omega_0 of ``y' = g(y)`` at a Hopf equilibrium ``u``.

    Kuznetsov (2004), Eq. 3.20: ``l1 = Re[<p, C(q,q,qbar)> - 2<p, B(q, A^-1 B(q,qbar))>
    + <p, B(qbar, (2 i w A)^-1 B(q,q))>] / (2 w)`` with ``A q = i w q``,
    ``A^T p = -i w p``, ``<q, q> = 1``, ``<p, q> = 1``. ``B`` and ``C`` are the
    second and third derivatives of ``g``, taken along real directions and
    extended by multilinearity, so ``g`` need not be holomorphic.
    """
    u = jnp.asarray(u, float)
    A = np.asarray(jax.jacfwd(g)(u))
    ev, V = np.linalg.eig(A)
    k = int(np.argmin(np.where(ev.imag > 1e-12 * max(1.0, np.abs(ev).max()), np.abs(ev.real), np.inf)))
    if not np.isfinite(ev[k].real) or ev[k].imag <= 0:
        return float("nan"), 0.0
    w = float(ev[k].imag)
    q = V[:, k] / np.linalg.norm(V[:, k])
    evl, W = np.linalg.eig(A.T)
    j = int(np.argmin(np.abs(evl - np.conj(ev[k]))))
    pv = W[:, j]
    pv = pv / np.conj(np.vdot(pv, q))  # <p, q> = conj(p) . q = 1

    d2 = jax.jit(lambda x, y: jax.jvp(lambda z: jax.jvp(g, (z,), (y,))[1], (u,), (x,))[1])
    d3 = jax.jit(lambda x, y, z: jax.jvp(lambda s: jax.jvp(lambda r: jax.jvp(g, (r,), (z,))[1], (s,), (y,))[1],
                                         (u,), (x,))[1])

    def B(x, y):
        xr, xi, yr, yi = (jnp.asarray(v) for v in (x.real, x.imag, y.real, y.imag))
        return (np.asarray(d2(xr, yr)) - np.asarray(d2(xi, yi))
                + 1j * (np.asarray(d2(xr, yi)) + np.asarray(d2(xi, yr))))

    def C(x, y, z):
        out = 0j
        for a, ca in ((x.real, 1), (x.imag, 1j)):
            for b, cb in ((y.real, 1), (y.imag, 1j)):
                for c, cc in ((z.real, 1), (z.imag, 1j)):
                    out = out + ca * cb * cc * np.asarray(d3(jnp.asarray(a), jnp.asarray(b), jnp.asarray(c)))
        return out

    qb = np.conj(q)
    n = A.shape[0]
    t1 = np.vdot(pv, C(q, q, qb))
    t2 = np.vdot(pv, B(q, np.linalg.solve(A, B(q, qb))))
    t3 = np.vdot(pv, B(qb, np.linalg.solve(2j * w * np.eye(n) - A, B(q, q))))
    return float((t1 - 2 * t2 + t3).real / (2 * w)), w


# ---------------------------------------------------------------------------
# Test functions and event detection
# ---------------------------------------------------------------------------

def fold_test(ev: Complex[Array, "... n"]) -> np.ndarray:
    """det J = prod(l_i): changes sign where a real eigenvalue crosses 0."""
    return np.prod(np.asarray(ev), axis=-1).real


def hopf_test(ev: Complex[Array, "... n"]) -> np.ndarray:
    """The bialternate product prod_{i<j}(l_i + l_j): changes sign where a pair's sum crosses 0."""
    ev = np.asarray(ev)
    i, j = np.triu_indices(ev.shape[-1], 1)
    return np.prod(ev[..., i] + ev[..., j], axis=-1).real


def _crossing_pair_is_complex(ev0: np.ndarray, ev1: np.ndarray) -> bool:
    """Whether a sign change of ``hopf_test`` between two points comes from a complex pair (Hopf).

    The bialternate product factors into ``2 Re(l)`` over the complex pairs,
    ``l_i + l_j`` over the real pairs (a neutral saddle where one vanishes)
    and ``|l_i + l_j|^2 > 0`` over the mixed ones; a Hopf point is a sign
    change of the first factor. Where the number of pairs differs (a real
    pair became complex in between) the refinement decides.
    """
    def pairs(ev):
        scale = max(1.0, float(np.abs(ev).max()))
        return ev[ev.imag > 1e-9 * scale]

    c0, c1 = pairs(ev0), pairs(ev1)
    if len(c0) != len(c1):
        return True
    return bool(np.prod(c0.real) * np.prod(c1.real) < 0)


def _sort_ev(ev: np.ndarray) -> np.ndarray:
    order = np.lexsort((-ev.imag, -ev.real), axis=-1)
    return np.take_along_axis(ev, order, axis=-1)


def _events(f, t, fld, args, params, states, dpds, ev) -> list[Event]:
    out: list[Event] = []
    tf, th = fold_test(ev), hopf_test(ev)
    for i in range(len(params) - 1):
        p0, p1 = float(params[i]), float(params[i + 1])
        umid = 0.5 * (states[i] + states[i + 1])
        chord = float(np.hypot(np.linalg.norm(states[i + 1] - states[i]), p1 - p0))

        def near(u, p):  # the refined point belongs to this segment, not to another branch
            return float(np.hypot(np.linalg.norm(np.asarray(u) - umid), float(p) - 0.5 * (p0 + p1))) <= chord
        if tf[i] * tf[i + 1] < 0:
            turn = dpds[i] * dpds[i + 1] <= 0
            s = tf[i] / (tf[i] - tf[i + 1])
            u, p, a, ok = _fold_refine(f, t, fld, args, jnp.asarray(umid), jnp.asarray(0.5 * (p0 + p1)))
            ok = bool(ok) and near(u, p)
            if not ok:
                u, p, a = states[i] + s * (states[i + 1] - states[i]), p0 + s * (p1 - p0), np.nan
            out.append(Event("fold" if turn else "branch_point", float(p), jnp.asarray(u),
                             float(a) if turn else float("nan"), 0.0, (p0, p1), (float(tf[i]), float(tf[i + 1])),
                             i, ok))
        if th[i] * th[i + 1] < 0 and _crossing_pair_is_complex(ev[i], ev[i + 1]):
            s = th[i] / (th[i] - th[i + 1])
            u, p, omega, ok = _hopf_refine(f, t, fld, args, jnp.asarray(umid), jnp.asarray(0.5 * (p0 + p1)))
            ok = bool(ok) and near(u, p)
            if ok:
                l1, omega = lyapunov_coefficient(lambda y, p=p: _rhs(f, t, fld, args)(y, p), u)
            else:
                u, p = states[i] + s * (states[i + 1] - states[i]), p0 + s * (p1 - p0)
                l1, omega = float("nan"), float(np.abs(ev[i].imag).max())
            out.append(Event("hopf", float(p), jnp.asarray(u), l1, float(omega), (p0, p1),
                             (float(th[i]), float(th[i + 1])), i, ok))
    return out


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def _check_span(span) -> tuple[float, float]:
    try:
        p0, p1 = (float(s) for s in span)
    except (TypeError, ValueError):
        raise ContinuationError(f"span must be two numbers (start, end), got {span!r}") from None
    if not (np.isfinite(p0) and np.isfinite(p1)):
        raise ContinuationError(f"span must be finite, got {span!r}")
    if p0 == p1:
        raise ContinuationError(f"span is empty: start and end are both {p0}")
    return p0, p1


def _pscale(p0: float, p1: float, ds_max: float, dp_max: float | None) -> float:
    dp = abs(p1 - p0) / 100.0 if dp_max is None else float(dp_max)
    if not dp > 0:
        raise ContinuationError(f"dp_max must be positive, got {dp_max!r}")
    return dp / ds_max


def _trim(params, states, res, n_valid, span, max_norm) -> tuple[int, str]:
    lo, hi = min(span), max(span)
    outside = (params[:n_valid] < lo - 1e-12) | (params[:n_valid] > hi + 1e-12)
    big = ~np.isfinite(res[:n_valid]) | (np.linalg.norm(states[:n_valid], axis=1) > max_norm)
    bad = res[:n_valid] > BRANCH_TOL
    stops = [(int(np.argmax(m)), why) for m, why in ((outside, "span"), (big, "state bound"),
                                                      (bad, "corrector failed")) if m.any()]
    if not stops:
        return n_valid, "max_steps"
    k, why = min(stops)
    return k, why


def continue_equilibrium(
    f: Callable,
    y0: Float[Array, " n"],
    args: PyTree,
    parameter: str,
    span: tuple[float, float],
    *,
    t: float = 0.0,
    ds: float = 1e-3,
    ds_max: float = 0.05,
    max_steps: int = 2000,
    max_norm: float = 1e4,
    events: bool = True,
    dp_max: float | None = None,
) -> Branch:
    """Continue the equilibrium ``y0`` of ``f(t, y, args)`` in ``args[parameter]`` from ``span[0]`` toward ``span[1]``.

    Pseudo-arclength continuation (it passes folds) with fold and Hopf points
    detected by sign changes of their test functions and refined on the
    extended systems, each Hopf point with its first Lyapunov coefficient.
    For the helicopter, ``f`` is ``vector_field`` (Eq. 12/16) and
    ``parameter`` a paper name such as ``"I_z"``.

    Arguments:
        f: the vector field ``f(t, y, args)``.
        y0: an equilibrium at ``parameter = span[0]`` (``max|f| < 1e-6``; it is polished).
        args: ``HeliParams``, a dict or a dataclass holding ``parameter``.
        parameter: the name of the continued field (a Table 1 name for ``HeliParams``).
        span: ``(start, end)``; the branch stops when it leaves ``[min, max]``.
        t: the time at which the (autonomous) field is evaluated.
        ds, ds_max: initial and largest arclength step in (y, q), q = p / (dp_max / ds_max).
        dp_max: the largest step in the parameter (default: a hundredth of the span).
        max_steps: most continuation steps.
        max_norm: the branch stops when |y| passes this.
        events: detect and refine fold and Hopf points.

    Returns a ``Branch``. Bad input raises ``ContinuationError`` (a ValueError).
    """
    y0 = jnp.asarray(y0, float)
    if y0.ndim != 1 or not bool(jnp.all(jnp.isfinite(y0))):
        raise ContinuationError(f"y0 must be a finite 1-D state, got shape {tuple(y0.shape)}")
    (b,) = _continue(f, y0[None], args, parameter, span, strict=True, t=t, ds=ds, ds_max=ds_max,
                     max_steps=max_steps, max_norm=max_norm, events=events, dp_max=dp_max)
    return b


def continue_all(f: Callable, states: Float[Array, "k n"], args: PyTree, parameter: str,
                 span: tuple[float, float], **settings: Any) -> list[Branch | str]:
    """Continue every equilibrium in ``states`` (e.g. ``find_equilibria(...).states``) in one batched call.

    The same continuation as ``continue_equilibrium`` (whose keyword
    ``settings`` it takes: ``t``, ``ds``, ``ds_max``, ``max_steps``,
    ``max_norm``, ``events``, ``dp_max``), vmapped over the starts. Returns one ``Branch``
    per start or, for a start that is not an equilibrium, a one-line reason
    instead: a batch never raises for one point.

    Arguments:
        f: the vector field ``f(t, y, args)``.
        states: the starts, one equilibrium per row (shape ``(k, n)``).
        args: the field's parameters (``HeliParams``, a dict or a dataclass), shared by every start.
        parameter: the name of the parameter to continue in (a field of ``args``, or a key of a dict).
        span: ``(start, end)`` of the parameter; the continuation starts at ``start``.
        **settings: keyword settings of :func:`continue_equilibrium` (``t``, ``ds``, ``ds_max``,
            ``max_steps``, ``max_norm``, ``events``, ``dp_max``).

    Returns:
        A list with, per start, a ``Branch`` or a string saying why that start was not continued.

    Raises:
        ContinuationError: input that is wrong for every start (an unknown parameter, an empty span).
    """
    defaults = dict(t=0.0, ds=1e-3, ds_max=0.05, max_steps=2000, max_norm=1e4, events=True, dp_max=None)
    unknown = set(settings) - set(defaults)
    if unknown:
        raise ContinuationError(f"unknown setting {sorted(unknown)[0]!r}{did_you_mean(sorted(unknown)[0], defaults)}")
    return _continue(f, jnp.asarray(states, float).reshape(len(states), -1), args, parameter, span, strict=False,
                     **{**defaults, **settings})


def _continue(f, Y, args, parameter, span, *, strict, t, ds, ds_max, max_steps, max_norm, events, dp_max):
    fld = _field_of(args, parameter)
    p0, p1 = _check_span(span)
    if max_steps < 1 or not ds > 0 or not ds_max >= ds:
        raise ContinuationError(f"need max_steps >= 1 and 0 < ds <= ds_max, got {max_steps}, {ds}, {ds_max}")
    pscale = _pscale(p0, p1, ds_max, dp_max)
    a = _as_arrays(args)
    pj = jnp.asarray(p0)
    if strict:  # one start: a bad one is the caller's error, named before any compile
        r0 = float(jnp.max(jnp.abs(f(t, Y[0], _set(a, fld, pj)))))
        if not r0 < START_TOL:
            raise ContinuationError(f"y0 is not an equilibrium at {parameter} = {p0:g}: max|f(y0)| = {r0:.3g} "
                                    f"(needs < {START_TOL:g}; find_equilibria gives one)")
    polished, r0 = jax.vmap(lambda y: _newton_start(f, t, fld, a, y, pj))(Y)
    r0 = np.asarray(r0)
    if strict and not r0[0] < BRANCH_TOL:
        raise ContinuationError(f"y0 does not polish to an equilibrium at {parameter} = {p0:g}: "
                                f"max|f| = {r0[0]:.3g} after Newton")
    out = jax.vmap(lambda y: _scan(f, t, fld, a, y, pj, jnp.asarray(p1), jnp.asarray(pscale), jnp.asarray(ds),
                                   jnp.asarray(ds_max),
                                   jnp.asarray(1e-11), int(max_steps), jnp.asarray(25)))(polished)
    out = [np.asarray(o) for o in out]
    branches: list[Branch | str] = []
    for k in range(Y.shape[0]):
        if not r0[k] < BRANCH_TOL:
            branches.append(f"start {k} is not an equilibrium: max|f| = {r0[k]:.3g} after Newton")
            continue
        branches.append(_assemble(f, t, fld, a, parameter, (p0, p1), max_norm, events, *(o[k] for o in out)))
    return branches


def _assemble(f, t, fld, args, parameter, span, max_norm, events, params, states, dpds, res, J, n_valid) -> Branch:
    m, end = _trim(params, states, res, int(n_valid), span, max_norm)
    params, states, dpds, res, J = params[:m], states[:m], dpds[:m], res[:m], J[:m]
    ev = _sort_ev(np.linalg.eigvals(J)) if m else np.zeros((0, states.shape[1]), complex)
    stable = np.all(ev.real < 0, axis=1)
    evs = tuple(_events(f, t, fld, args, params, states, dpds, ev)) if events else ()
    return Branch(parameter, jnp.asarray(params), jnp.asarray(states), jnp.asarray(ev), jnp.asarray(stable),
                  jnp.asarray(res), evs, end)


# ---------------------------------------------------------------------------
# Two-parameter curves
# ---------------------------------------------------------------------------

class Curve(eqx.Module):
    """A curve of fold or Hopf points in the plane of two parameters.

    ``points[:, 0]`` is ``parameters[0]``, ``points[:, 1]`` ``parameters[1]``;
    ``states`` the equilibrium at each point; ``residual`` the max-norm of the
    extended system (fold: ``f, J v``; Hopf: ``f`` and the eigenvalue on the
    axis) re-evaluated by helijax. A curve that ends at the box (``end ==
    "box"``) keeps its first point past the box's edge.

    Attributes:
        kind: ``"fold"`` or ``"hopf"`` (static).
        parameters: the two parameters' names (static).
        points: the curve in their plane, one point per row.
        states: the equilibrium at each point.
        residual: the extended system's max-norm at each point.
        end: why the curve stopped, e.g. ``"box"`` or ``"max_steps"`` (static).
    """

    kind: str = eqx.field(static=True)
    parameters: tuple[str, str] = eqx.field(static=True)
    points: Float[Array, "m 2"]
    states: Float[Array, "m n"]
    residual: Float[Array, " m"]
    end: str = eqx.field(static=True)


@eqx.filter_jit
def _curve_scan(f, t, flds, free, kind, args, u, pvec, q1, pscale, ds, ds_max, max_steps):
    from jaxcont.bifurcations.curves import fold_curve_problem, hopf_curve_problem
    from jaxcont.core.scan_continuation import pseudo_arclength_scan
    from jaxcont.solvers.protocols import Dense

    def f2(uu, pp, a):
        return f(t, uu, _set(_set(a, flds[0], pp[0]), flds[1], pp[1]))

    make = fold_curve_problem if kind == "fold" else hopf_curve_problem
    prob = make(f2, u, pvec, free=free, args=args, tol=1e-10, max_iter=40)
    F = lambda X, q: prob.f(X, q, args)
    q0 = prob.p0
    G = lambda X, s: F(X, q0 + pscale * s)  # scaled as in _scan
    res = pseudo_arclength_scan(G, prob.u0, jnp.zeros_like(q0), (q1 - q0) / pscale, ds, ds * 1e-4, ds_max,
                                jnp.asarray(1e-10), max_steps, jnp.asarray(25), Dense(), jnp.asarray(True))
    n = u.shape[0]
    X, q = res.states, q0 + pscale * res.params
    other = X[:, n]
    pts = jnp.stack([q, other], 1) if free == 0 else jnp.stack([other, q], 1)
    resid = jax.vmap(lambda x, qq: jnp.max(jnp.abs(F(x, qq))))(X, q)
    return pts, X[:, :n], resid, res.n_valid


def continue_curve(
    f: Callable,
    event: Event,
    args: PyTree,
    parameters: tuple[str, str],
    span: tuple[float, float],
    *,
    free: int = 0,
    t: float = 0.0,
    ds: float = 0.01,
    ds_max: float = 2.0,
    max_steps: int = 4000,
    box: tuple[tuple[float, float], tuple[float, float]] | None = None,
    max_norm: float = 1e3,
    dp_max: float | None = None,
) -> Curve:
    """Continue a fold or Hopf point in two parameters: the curve of such points in their plane.

    Arguments:
        f: the vector field ``f(t, y, args)``.
        event: a refined ``"fold"`` or ``"hopf"`` event of a branch, whose
            parameter is one of ``parameters``; ``args`` hold the other's value.
        args: the parameters at the event (the branch's own parameter is set from the event).
        parameters: the two names, e.g. ``("I_y", "I_z")``.
        span: ``(start, end)`` of ``parameters[free]``; start must be its value in ``args``.
        free: which of the two is the continuation parameter; the other is solved for.
        ds, ds_max, max_steps: the arclength steps in (y, other parameter, eigenvector, q) and their number.
        dp_max: the largest step in ``parameters[free]`` (default: a hundredth of the span).
        box: stop where the curve leaves ``[lo0, hi0] x [lo1, hi1]``.
        max_norm: stop where the equilibrium's |y| passes this.
    """
    if event.kind not in ("fold", "hopf"):
        raise ContinuationError(f"only fold and hopf events can be continued, got {event.kind!r}")
    if free not in (0, 1):
        raise ContinuationError(f"free must be 0 or 1, got {free!r}")
    flds = (_field_of(args, parameters[0]), _field_of(args, parameters[1]))
    p0, p1 = _check_span(span)
    a = _as_arrays(args)
    pvec = [float(_get(a, flds[0])), float(_get(a, flds[1]))]
    pvec[free] = p0
    pts, U, res, nv = (np.asarray(o) for o in _curve_scan(
        f, t, flds, free, event.kind, a, jnp.asarray(event.state), jnp.asarray(pvec), jnp.asarray(p1),
        jnp.asarray(_pscale(p0, p1, ds_max, dp_max)), jnp.asarray(ds), jnp.asarray(ds_max), int(max_steps)))
    nv = int(nv)
    if box is None:
        box = ((min(p0, p1), max(p0, p1)), (-np.inf, np.inf)) if free == 0 else \
              ((-np.inf, np.inf), (min(p0, p1), max(p0, p1)))
    inside = np.all([(pts[:nv, d] >= box[d][0]) & (pts[:nv, d] <= box[d][1]) for d in (0, 1)], axis=0)
    bad = ~(res[:nv] < 1e-8)
    big = np.linalg.norm(U[:nv], axis=1) > max_norm
    end, m = "max_steps", nv
    for mask, why in ((~inside, "box"), (big, "state bound"), (bad, "corrector failed")):
        if mask.any() and int(np.argmax(mask)) < m:
            m, end = int(np.argmax(mask)), why
    if end == "box" and m < nv:
        m += 1  # keep the first point past the edge: the curve visibly reaches it
    return Curve(event.kind, tuple(parameters), jnp.asarray(pts[:m]), jnp.asarray(U[:m]), jnp.asarray(res[:m]), end)


# ---------------------------------------------------------------------------
# HDF5: branches and curves
# ---------------------------------------------------------------------------

BRANCHES_FORMAT = "helijax-branches-1"
CURVES_FORMAT = "helijax-curves-1"


def _save_groups(path: str, fmt: str, prefix: str, items: Sequence, datasets: tuple[str, ...],
                 attrs_of: Callable[[Any], dict[str, str]], attrs: dict | None) -> None:
    import json

    import h5py

    with h5py.File(path, "w") as h:
        h.attrs["helijax_format"] = fmt
        h.attrs["attrs_json"] = json.dumps(attrs or {})
        for k, item in enumerate(items):
            g = h.create_group(f"{prefix}_{k:03d}")
            for key, val in attrs_of(item).items():
                g.attrs[key] = val
            for name in datasets:
                if getattr(item, name, None) is not None:  # a cycle curve's periods/angles/multipliers
                    g.create_dataset(name, data=np.asarray(getattr(item, name)))


def save_branches(path: str, branches: Sequence[Branch], attrs: dict | None = None) -> None:
    """Write branches to an HDF5 "branches" file: one group per branch, its events as JSON."""
    import json

    _save_groups(path, BRANCHES_FORMAT, "branch", branches, ("params", "states", "eigenvalues", "stable", "residual"),
                 lambda b: {"parameter": b.parameter, "end": b.end,
                            "events_json": json.dumps([e.describe() for e in b.events])}, attrs)


#: The datasets of a cycle curve (``cycle_curves.CycleCurve``) stored beside a curve's points, states and residual.
CYCLE_CURVE_DATASETS = ("periods", "angles", "multipliers")


def save_curves(path: str, curves: Sequence[Curve], attrs: dict | None = None) -> None:
    """Write two-parameter curves to an HDF5 "curves" file (``helijax plot MAP.h5 --overlay`` reads it).

    Equilibrium curves (``Curve``) and cycle curves (``CycleCurve``: period doubling, Neimark-Sacker,
    fold of cycles, with their periods, angles and multipliers) may share one file.
    """
    import json

    _save_groups(path, CURVES_FORMAT, "curve", curves, ("points", "states", "residual") + CYCLE_CURVE_DATASETS,
                 lambda c: {"kind": c.kind, "end": c.end, "parameters": json.dumps(list(c.parameters))}, attrs)


def load_curves(path: str) -> list[dict[str, Any]]:
    """The curves of a curves file as dicts (kind, parameters, points, states, residual, end; a cycle curve's
    periods, angles and multipliers too).

    Arguments:
        path: a curves file (written by ``helijax continue ... --curves FILE``, i.e. ``save_curves``).

    Returns:
        One dict per curve, in the file's order.
    """
    import json

    import h5py

    with h5py.File(path, "r") as h:
        if h.attrs.get("helijax_format") != CURVES_FORMAT:
            raise ContinuationError(f"{path} is not a helijax curves file (helijax_format "
                                    f"{h.attrs.get('helijax_format')!r})")
        return [{"kind": str(g.attrs["kind"]), "end": str(g.attrs["end"]),
                 "parameters": tuple(json.loads(g.attrs["parameters"])),
                 **{n: g[n][()] for n in ("points", "states", "residual") + CYCLE_CURVE_DATASETS if n in g}}
                for _, g in sorted(h.items())]
