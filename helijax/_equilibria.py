"""Equilibria of Eq. 12/16: multi-start Newton, deduplication, eigenvalues, labels.

The trigonometric terms give infinitely many equilibria; a search finds those
whose basin of Newton attraction intersects the start box. Starts are a
scrambled Halton design over the box, never seeded with the paper's values.
"""

from __future__ import annotations

import enum
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Complex, Float, Int, PyTree

from ._model import as_arrays, vector_field

#: Default search box: |omega| <= 100 rad/s, |a|, |b| <= 8 rad. Wide enough for
#: every equilibrium the paper reports (|omega_x| ~ 63, b ~ 6.4).
DEFAULT_LOWER = (-100.0, -100.0, -100.0, -8.0, -8.0)
DEFAULT_UPPER = (100.0, 100.0, 100.0, 8.0, 8.0)


class Stability(enum.StrEnum):
    """The linear stability type of an equilibrium, from its Jacobian's eigenvalues."""

    STABLE_NODE = "stable-node"
    STABLE_FOCUS = "stable-focus"
    UNSTABLE_NODE = "unstable-node"
    UNSTABLE_FOCUS = "unstable-focus"
    SADDLE = "saddle"
    SADDLE_FOCUS = "saddle-focus"
    NON_HYPERBOLIC = "non-hyperbolic"

    @property
    def is_sink(self) -> bool:
        """Every eigenvalue in the open left half-plane."""
        return self in (Stability.STABLE_NODE, Stability.STABLE_FOCUS)

    @property
    def is_saddle(self) -> bool:
        """Eigenvalues on both sides of the imaginary axis."""
        return self in (Stability.SADDLE, Stability.SADDLE_FOCUS)


class Equilibria(eqx.Module):
    """Distinct equilibria found, sorted by distance from the origin.

    Attributes:
        states: the equilibria, one per row.
        eigenvalues: each one's Jacobian eigenvalues, sorted by descending real part.
        residual: ``max |f(E)|`` after polishing.
        hits: how many Newton starts converged to each.
        labels: each one's :class:`Stability` (static).
        n_starts: how many starts were tried (static).
    """

    states: Float[Array, "m n"]
    eigenvalues: Complex[Array, "m n"]  # sorted by descending real part
    residual: Float[Array, " m"]  # max |f(E)| after polishing
    hits: Int[Array, " m"]  # how many starts converged to each
    labels: tuple[Stability, ...] = eqx.field(static=True)
    n_starts: int = eqx.field(static=True)

    def __len__(self) -> int:
        return len(self.labels)

    def stable(self) -> Float[Array, "s n"]:
        """States of the stable equilibria (sinks: every eigenvalue in the left half-plane)."""
        idx = [i for i, lab in enumerate(self.labels) if Stability(lab).is_sink]
        return self.states[np.asarray(idx, dtype=int)]

    def nearest(self, y: Float[Array, " n"]) -> int:
        """Index of the equilibrium closest to ``y`` (Euclidean)."""
        return int(np.argmin(np.linalg.norm(np.asarray(self.states) - np.asarray(y), axis=1)))


def halton(n: int, d: int, seed: int = 0) -> np.ndarray:
    """n points of a d-dimensional Halton sequence in [0, 1)^d, randomly shifted mod 1."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37][:d]
    out = np.empty((n, d))
    idx = np.arange(1, n + 1)
    for j, p in enumerate(primes):
        f, x, i = 1.0, np.zeros(n), idx.copy()
        while np.any(i > 0):
            f /= p
            x += f * (i % p)
            i //= p
        out[:, j] = x
    shift = np.random.default_rng(seed).random(d)
    return (out + shift) % 1.0


def classify_eigenvalues(ev: np.ndarray, rtol: float = 1e-9) -> Stability:
    """The stability type of an equilibrium with Jacobian eigenvalues ``ev`` (a :class:`Stability`, a str).

    Arguments:
        ev: the eigenvalues, any order.
        rtol: a real part within ``rtol * max(1, max|ev|)`` of zero is zero
            (non-hyperbolic); an imaginary part beyond it makes a focus.
    """
    ev = np.asarray(ev)
    scale = max(1.0, float(np.max(np.abs(ev))))
    re = ev.real
    if np.any(np.abs(re) <= rtol * scale):
        return Stability.NON_HYPERBOLIC
    complex_ = bool(np.any(np.abs(ev.imag) > rtol * scale))
    if np.all(re < 0):
        return Stability.STABLE_FOCUS if complex_ else Stability.STABLE_NODE
    if np.all(re > 0):
        return Stability.UNSTABLE_FOCUS if complex_ else Stability.UNSTABLE_NODE
    return Stability.SADDLE_FOCUS if complex_ else Stability.SADDLE


def jacobian(f: Callable, y: Float[Array, " n"], args: PyTree, t: float = 0.0) -> Float[Array, "n n"]:
    """The Jacobian of ``f(t, ., args)`` at ``y`` by forward-mode autodiff.

    Arguments:
        f: the vector field ``f(t, y, args)``.
        y: the state.
        args: the field's parameters.
        t: the time (matters for a switched controller).
    """
    return jax.jacfwd(lambda u: f(t, u, args))(jnp.asarray(y))


def exact_exponents(f: Callable, y: Float[Array, " n"], args: PyTree, t: float = 0.0,
                    tol: float = 1e-8) -> np.ndarray | None:
    """Exact Lyapunov exponents at a state that is an equilibrium (``max|f| < tol``), else None.

    They are the real parts of the Jacobian's eigenvalues there, descending:
    the limit that a finite-time estimate of a sink approaches as 1/T.
    """
    y = jnp.asarray(y)
    if not (float(jnp.max(jnp.abs(f(t, y, args)))) < tol):
        return None
    return np.sort(np.linalg.eigvals(np.asarray(jacobian(f, y, args, t))).real)[::-1]


@eqx.filter_jit
def _jacobians(f, args, states, t):
    # One compiled program for every equilibrium of every call (eager jacfwd took 36 ms per state).
    return jax.vmap(lambda y: jax.jacfwd(lambda u: f(t, u, args))(y))(states)


@eqx.filter_jit
def _newton_batch(f, args, starts, t, rtol, atol, max_steps):
    solver = optx.Newton(rtol=rtol, atol=atol)

    def one(y0):
        sol = optx.root_find(
            lambda y, a: f(t, y, a), solver, y0, args, max_steps=max_steps, throw=False
        )
        y = sol.value

        # Two extra full Newton steps polish to machine precision; Newton's
        # own stopping rule leaves ~atol.
        def polish(y, _):
            J = jax.jacfwd(lambda u: f(t, u, args))(y)
            step = jnp.linalg.solve(J, f(t, y, args))
            return jnp.where(jnp.all(jnp.isfinite(step)), y - step, y), None

        y, _ = jax.lax.scan(polish, y, None, length=2)
        res = jnp.max(jnp.abs(f(t, y, args)))
        return y, res

    return jax.vmap(one)(starts)


def find_equilibria(
    params: PyTree,
    *,
    f: Callable = vector_field,
    n_starts: int = 4096,
    lower: Float[Array, " n"] | tuple = DEFAULT_LOWER,
    upper: Float[Array, " n"] | tuple = DEFAULT_UPPER,
    t: float = float("inf"),
    tol: float = 1e-8,
    dedupe_tol: float = 1e-6,
    max_steps: int = 200,
    seed: int = 0,
    in_box: bool = True,
) -> Equilibria:
    """All equilibria of ``f(t, y, params)`` reached by Newton from ``n_starts`` starts.

    The starts are a shifted Halton design in the box ``[lower, upper]``; each
    converged point with ``max|f| < tol`` (absolute) is
    kept, and points closer than ``dedupe_tol`` (relative to |E|) are merged.
    ``t = inf`` evaluates a switched controller in its on state (Eq. 16 with
    Eq. 19 for ``t >= t_on``); pass ``t=0.0`` for the pre-switch field.
    Each equilibrium carries its Jacobian eigenvalues and a stability label.
    With ``in_box`` (the default) only equilibria inside the box are returned:
    Newton also lands on far-away ones, but only the box is searched densely.

    Arguments:
        params: the field's parameters (``HeliParams`` for the helicopter, any PyTree for another ``f``).
        f: the vector field ``f(t, y, params)`` (default: the helicopter's Eq. 12/16).
        n_starts: how many Newton starts (points of the Halton design).
        lower: the lower corner of the search box, one value per state component.
        upper: the upper corner of the search box (every component above ``lower``'s).
        t: the time at which ``f`` is evaluated (``inf``: a switched controller's on state).
        tol: a converged point is kept when ``max|f| < tol`` there (absolute).
        dedupe_tol: points closer than this, relative to ``|E|``, are one equilibrium.
        max_steps: Newton steps per start.
        seed: the shift of the Halton design.
        in_box: return only the equilibria inside ``[lower, upper]``.

    Returns:
        An ``Equilibria``: ``states``, ``eigenvalues`` (of the Jacobian, autodiff), ``residual``, ``hits``
        (how many starts reached each), stability ``labels`` and ``n_starts``; ``.stable()`` selects the sinks.

    Raises:
        ValueError: ``lower`` and ``upper`` not 1-D of equal length, ``upper <= lower`` in a component, or
            ``n_starts < 1``.
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.shape != upper.shape or lower.ndim != 1:
        raise ValueError(f"lower and upper must be 1-D of equal length, got {lower.shape}, {upper.shape}")
    if not np.all(upper > lower):
        raise ValueError("upper must exceed lower in every component")
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
    n = lower.size
    starts = lower + (upper - lower) * halton(n_starts, n, seed)
    ys, res = _newton_batch(f, as_arrays(params), jnp.asarray(starts), t, 1e-12, 1e-12, max_steps)
    ys, res = np.asarray(ys), np.asarray(res)
    ok = np.all(np.isfinite(ys), axis=1) & (res < tol)
    if in_box:
        ok &= np.all((ys >= lower) & (ys <= upper), axis=1)
    ys, res = ys[ok], res[ok]

    reps: list[np.ndarray] = []
    rres: list[float] = []
    hits: list[int] = []
    for y, r in zip(ys[np.argsort(res)], np.sort(res)):
        for i, e in enumerate(reps):
            if np.linalg.norm(y - e) <= dedupe_tol * max(1.0, np.linalg.norm(e)):
                hits[i] += 1
                break
        else:
            reps.append(y)
            rres.append(float(r))
            hits.append(1)
    order = np.argsort([np.linalg.norm(e) for e in reps]) if reps else np.zeros(0, int)
    states = np.asarray([reps[i] for i in order]).reshape(-1, n)
    evs, labels = [], []
    jacs = np.asarray(_jacobians(f, as_arrays(params), jnp.asarray(states), t)) if len(states) else []
    for J in jacs:
        ev = np.linalg.eigvals(J)
        ev = ev[np.lexsort((-ev.imag, -ev.real))]
        evs.append(ev)
        labels.append(classify_eigenvalues(ev))
    return Equilibria(
        states=jnp.asarray(states),
        eigenvalues=jnp.asarray(np.asarray(evs, dtype=complex).reshape(-1, n)),
        residual=jnp.asarray(np.asarray([rres[i] for i in order], dtype=float)),
        hits=jnp.asarray(np.asarray([hits[i] for i in order], dtype=int)),
        labels=tuple(labels),
        n_starts=int(n_starts),
    )
