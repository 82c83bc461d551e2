"""Trajectories of Eq. 12/16 (optionally with the Euler angles of Eq. 5) via diffrax."""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PyTree

from ._model import EULER_NAMES, STATE_NAMES, vector_field, vector_field_euler
from ._status import Status


class RK4(diffrax.AbstractERK):
    """The classical fourth-order Runge-Kutta method, for fixed steps.

    diffrax ships no classical RK4; this is its Butcher tableau. It has no
    embedded error estimate, so use it with a constant step only.
    """

    tableau: ClassVar[diffrax.ButcherTableau] = diffrax.ButcherTableau(
        c=np.array([0.5, 0.5, 1.0]),
        b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
        b_error=np.zeros(4),
        a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    )
    interpolation_cls: ClassVar[Callable[..., diffrax.AbstractLocalInterpolation]] = (
        diffrax.ThirdOrderHermitePolynomialInterpolation.from_k
    )

    def order(self, terms):
        del terms
        return 4


class Solver(str, enum.Enum):
    """The trajectory solvers: adaptive (PID step control with rtol/atol) or fixed-step RK4."""

    TSIT5 = "tsit5"
    DOPRI5 = "dopri5"
    DOPRI8 = "dopri8"
    RK4 = "rk4"

    @classmethod
    def parse(cls, solver: str | Solver) -> Solver:
        """The solver a name means, or a one-line ValueError listing the choices."""
        try:
            return cls(solver)
        except ValueError:
            raise ValueError(f"unknown solver {solver!r}; choose one of {sorted(m.value for m in cls)}") from None

    @property
    def adaptive(self) -> bool:
        return self is not Solver.RK4

    def make(self) -> diffrax.AbstractSolver:
        return {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8, "rk4": RK4}[self.value]()


class Trajectory(eqx.Module):
    """A solved trajectory; fields may carry leading batch axes (under vmap).

    Attributes:
        ts: the output times.
        ys: the states at ``ts``; rows after a failure are NaN.
        status: a :class:`Status` code per trajectory.
        num_steps: the solver's accepted steps.
        names: the state components' names (static), for :meth:`component`.
    """

    ts: Float[Array, "*batch t"]
    ys: Float[Array, "*batch t n"]  # rows after a failure are NaN
    status: Int[Array, "*batch"]  # Status code per trajectory
    num_steps: Int[Array, "*batch"]
    names: tuple[str, ...] = eqx.field(static=True)

    def component(self, name: str) -> Float[Array, "*batch t"]:
        """One named state component, e.g. ``traj.component("omega_z")``."""
        if name not in self.names:
            raise ValueError(f"unknown component {name!r}; have {self.names}")
        return self.ys[..., self.names.index(name)]


def simulate(
    params: PyTree,
    y0: Float[ArrayLike, " n"],
    t1: float,
    *,
    t0: float = 0.0,
    saveat: int | Float[ArrayLike, " t"] = 1001,
    solver: str | Solver = "tsit5",
    dt: float | None = None,
    rtol: float = 1e-9,
    atol: float = 1e-9,
    euler: bool = False,
    euler0: Float[ArrayLike, " 3"] = (0.0, 0.0, 0.0),
    field: Callable | None = None,
    max_steps: int | None = None,
) -> Trajectory:
    """Integrate Eq. 12/16 (or any ``field(t, y, args)``) from ``t0`` to ``t1``.

    ``saveat`` is a number of equally spaced save times in ``[t0, t1]`` or an
    explicit increasing array. ``solver`` is ``"tsit5"``, ``"dopri5"`` or
    ``"dopri8"`` (adaptive, PID control with ``rtol``/``atol``) or ``"rk4"``
    (fixed step ``dt``). ``euler=True`` appends the Euler angles of Eq. 5
    (starting at ``euler0``) to the state. Works under vmap; a failed lane gets
    a nonzero ``status`` and NaN rows, never an exception.

    Arguments:
        params: the field's parameters (:class:`HeliParams` for the helicopter).
        y0: the initial state (5 components; with ``field``, any length).
        t1: the end time.
        t0: the start time.
        saveat: a number of equally spaced save times, or the times themselves.
        solver: a :class:`Solver` or its name.
        dt: the step of ``"rk4"``.
        rtol, atol: the adaptive solvers' tolerances.
        euler: append the Euler angles of Eq. 5 (helicopter only), starting at ``euler0``.
        field: another vector field ``field(t, y, params)`` (default: Eq. 12/16).
        max_steps: the solver's step budget (default: enough for the span).
    """
    solver = Solver.parse(solver)
    t0, t1 = float(t0), float(t1)
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"t1 must be finite and greater than t0={t0}, got {t1}")
    if not solver.adaptive:
        if dt is None or not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"solver 'rk4' needs a positive step dt, got {dt!r}")
    elif not (rtol > 0 and atol > 0):
        raise ValueError(f"rtol and atol must be positive, got rtol={rtol}, atol={atol}")
    if isinstance(saveat, (int, np.integer)):
        if saveat < 2:
            raise ValueError(f"saveat must be >= 2 save times, got {saveat}")
        ts = jnp.linspace(t0, t1, int(saveat))
    else:
        ts = jnp.asarray(saveat, dtype=float)
        if ts.ndim != 1 or ts.size < 1:
            raise ValueError("saveat must be a 1-D array of times")
    y0 = jnp.asarray(y0, dtype=float)
    names = STATE_NAMES if field is None else tuple(f"y{i}" for i in range(y0.shape[-1]))
    if field is None:
        if y0.shape[-1] != 5:
            raise ValueError(f"y0 must have 5 components {STATE_NAMES}, got shape {y0.shape}")
        field = vector_field
    if euler:
        if field is not vector_field:
            raise ValueError("euler=True applies to the helicopter field only")
        y0 = jnp.concatenate([y0, jnp.asarray(euler0, dtype=float)])
        field, names = vector_field_euler, STATE_NAMES + EULER_NAMES
    if max_steps is None:
        span = t1 - t0
        max_steps = int(math.ceil(span / dt)) + 1 if not solver.adaptive else max(16**4, int(span * 2000))
    return _solve(field, params, y0, ts, t0, t1, solver, dt, rtol, atol, max_steps, names)


@eqx.filter_jit
def _solve(field, params, y0, ts, t0, t1, solver: Solver, dt, rtol, atol, max_steps, names) -> Trajectory:
    if not solver.adaptive:
        controller = diffrax.ConstantStepSize()
        dt0 = dt
    else:
        controller = diffrax.PIDController(rtol=rtol, atol=atol)
        dt0 = None
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        solver.make(),
        t0=t0,
        t1=t1,
        dt0=dt0,
        y0=y0,
        args=params,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
        # Forward-only loop: no reverse-mode checkpointing overhead.
        adjoint=diffrax.ForwardMode(),
    )
    ys = sol.ys
    finite = jnp.isfinite(ys).all(axis=-1)
    ok_solver = sol.result == diffrax.RESULTS.successful
    max_steps_hit = sol.result == diffrax.RESULTS.max_steps_reached
    status = jnp.where(
        ok_solver,
        jnp.where(finite.all(), Status.OK, Status.NONFINITE),
        jnp.where(max_steps_hit, Status.MAX_STEPS, jnp.where(finite.all(), Status.SOLVER_FAILED, Status.NONFINITE)),
    ).astype(jnp.int32)
    ys = jnp.where(finite[:, None], ys, jnp.nan)
    return Trajectory(ts=ts, ys=ys, status=status, num_steps=sol.stats["num_steps"], names=names)
