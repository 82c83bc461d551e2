"""The hover attitude model of the paper: Table 1, Eqs. 5, 9, 10, 12, 13, 16-19.

This module is the single source of truth for every constant of the paper.
Tests, the CLI and the report read the numbers from here.
"""

from __future__ import annotations

import difflib
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

#: State components of Eq. 12, in order.
STATE_NAMES: tuple[str, ...] = ("omega_x", "omega_y", "omega_z", "a", "b")
#: Extra components appended by the Euler kinematics of Eq. 5.
EULER_NAMES: tuple[str, ...] = ("phi", "theta", "psi")
STATE_UNITS: dict[str, str] = {
    "omega_x": "rad/s",
    "omega_y": "rad/s",
    "omega_z": "rad/s",
    "a": "rad",
    "b": "rad",
    "phi": "rad",
    "theta": "rad",
    "psi": "rad",
}

#: Table 1 of the paper: name -> (value, unit, meaning).
#: The table prints the unit of tau as "s^-1"; tau is a time constant (it
#: enters Eq. 11 as -a/tau), so its unit is s.
TABLE1: dict[str, tuple[float, str, str]] = {
    "m": (8.2, "kg", "mass"),
    "g": (9.78, "m/s^2", "gravitational acceleration"),
    "I_x": (0.18, "kg m^2", "roll moment of inertia"),
    "I_y": (0.34, "kg m^2", "pitch moment of inertia"),
    "I_z": (0.28, "kg m^2", "yaw moment of inertia"),
    "h_m": (-0.235, "m", "main rotor hub height above CG"),
    "h_t": (0.08, "m", "tail rotor hub height above CG"),
    "l_t": (0.91, "m", "tail rotor hub distance behind CG"),
    "K_beta": (52.0, "N m/rad", "main rotor spring constant"),
    "A_b": (3.629, "1/s", "lateral-to-longitudinal flapping coupling"),
    "B_a": (3.993, "1/s", "longitudinal-to-lateral flapping coupling"),
    "tau": (0.1, "s", "main rotor flapping time constant"),
    "C_m": (0.004452, "m/sqrt(N)", "main rotor drag coefficient (Eq. 9)"),
    "D_m": (0.6304, "N m", "main rotor drag offset (Eq. 9)"),
    "C_t": (0.005066, "m/sqrt(N)", "tail rotor drag coefficient (Eq. 9)"),
    "D_t": (0.008488, "N m", "tail rotor drag offset (Eq. 9)"),
    "K_m": (80.44, "N", "main thrust gain (Eq. 10)"),
    "B_m": (88.48, "N", "main thrust offset (Eq. 10)"),
    "K_t": (18.46, "N", "tail thrust gain (Eq. 10)"),
    "B_t": (4.22, "N", "tail thrust offset (Eq. 10)"),
    "A_lon": (4.2, "1/s", "longitudinal cyclic input coefficient (Eq. 11)"),
    "B_lat": (4.2, "1/s", "lateral cyclic input coefficient (Eq. 11)"),
}

#: Defaults of the quantities that are not in Table 1.
#: T_t = 4 N is the value Sects. 3.2 and 5 use; k = 0 is the open loop.
EXTRA_DEFAULTS: dict[str, tuple[float, str, str]] = {
    "k": (0.0, "1", "feedback gain of Eq. 18/19"),
    "beta": (10.0, "1/rad", "tanh slope of Eq. 18/19"),
    "t_on": (0.0, "s", "time at which the feedback switches on"),
}
TAIL_THRUST_DEFAULT = 4.0

#: The controller channel -> the state equation the input enters (Eq. 16).
CHANNELS = ("u_lon", "u_lat")
SENSORS = ("a", "b")

_THRUST_KEYS = ("T_m", "T_t", "u_m", "u_t")
_STATIC_KEYS = ("channel", "sensor")
PARAM_NAMES: tuple[str, ...] = (
    tuple(TABLE1) + tuple(EXTRA_DEFAULTS) + _THRUST_KEYS + _STATIC_KEYS
)
PARAM_UNITS: dict[str, str] = {
    **{k: v[1] for k, v in TABLE1.items()},
    **{k: v[1] for k, v in EXTRA_DEFAULTS.items()},
    "T_m": "N",
    "T_t": "N",
    "u_m": "1",
    "u_t": "1",
}

_POSITIVE = ("m", "I_x", "I_y", "I_z", "tau")


def did_you_mean(name: str, choices) -> str:
    """A ' (did you mean X?)' hint for a misspelt name, or ''."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_value(name: str, value: Any) -> None:
    if isinstance(value, str):
        raise ValueError(f"parameter {name!r} must be a number, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        # A tracer inside jit/vmap: nothing concrete to validate.
        if hasattr(value, "aval"):
            return
        raise ValueError(f"parameter {name!r} must be a number, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"parameter {name!r} must be finite, got {value!r}")
    if name in _POSITIVE and np.any(arr <= 0):
        raise ValueError(f"parameter {name!r} must be positive, got {value!r}")


class HeliParams(eqx.Module):
    """Parameters of the hovering helicopter (Table 1 plus thrusts and control).

    ``HeliParams()`` is Table 1 with ``T_m = m g`` and ``T_t = 4 N`` (Sect. 3.2).
    Override any symbol by its paper name: ``HeliParams(I_x=0.29, k=18.0)``.

    Thrusts (Eq. 10, 13):
      * ``T_m``: a value in N, or omitted for ``m g``; or ``u_m`` for
        ``T_m = K_m u_m + B_m``.
      * ``T_t``: a value in N (default 4), ``"trim"`` for Eq. 13's
        ``T_t = Q_m / l_t``; or ``u_t`` for ``T_t = K_t u_t + B_t``.

    Control (Eqs. 16-19): ``u = -k tanh(beta * sensor)`` applied through
    ``channel`` (``"u_lon"`` adds ``A_lon u`` to da/dt, ``"u_lat"`` adds
    ``B_lat u`` to db/dt) for ``t >= t_on``. The paper's Eq. 19 is
    ``channel="u_lon", sensor="a"``, the default.

    The thrust rules are kept as static metadata and the thrusts and torques
    (``T_m``, ``T_t``, ``Q_m``, ``Q_t``, Eq. 9) are derived on access, so that
    ``eqx.tree_at`` or a vmapped ``m`` keeps ``T_m = m g`` consistent.
    All numeric fields are PyTree leaves: vmap over any of them.

    Attributes:
        m: mass (kg).
        g: gravitational acceleration (m/s^2).
        I_x: roll moment of inertia (kg m^2).
        I_y: pitch moment of inertia (kg m^2).
        I_z: yaw moment of inertia (kg m^2).
        h_m: main rotor hub height above CG (m).
        h_t: tail rotor hub height above CG (m).
        l_t: tail rotor hub distance behind CG (m).
        K_beta: main rotor spring constant (N m/rad).
        A_b: lateral-to-longitudinal flapping coupling (1/s).
        B_a: longitudinal-to-lateral flapping coupling (1/s).
        tau: main rotor flapping time constant (s).
        C_m: main rotor drag coefficient (Eq. 9) (m/sqrt(N)).
        D_m: main rotor drag offset (Eq. 9) (N m).
        C_t: tail rotor drag coefficient (Eq. 9) (m/sqrt(N)).
        D_t: tail rotor drag offset (Eq. 9) (N m).
        K_m: main thrust gain (Eq. 10) (N).
        B_m: main thrust offset (Eq. 10) (N).
        K_t: tail thrust gain (Eq. 10) (N).
        B_t: tail thrust offset (Eq. 10) (N).
        A_lon: longitudinal cyclic input coefficient (Eq. 11) (1/s).
        B_lat: lateral cyclic input coefficient (Eq. 11) (1/s).
        k: feedback gain of Eq. 18/19 (1).
        beta: tanh slope of Eq. 18/19 (1/rad).
        t_on: time at which the feedback switches on (s).
        thrust_main: ``T_m`` in N, or ``u_m``, as ``main_rule`` says.
        thrust_tail: ``T_t`` in N, or ``u_t``, as ``tail_rule`` says (unused for ``"trim"``).
        main_rule: how ``T_m`` is given: ``"mg"``, ``"T_m"`` or ``"u_m"`` (static).
        tail_rule: how ``T_t`` is given: ``"T_t"``, ``"trim"`` or ``"u_t"`` (static).
        channel: where the control enters, ``"u_lon"`` or ``"u_lat"`` (static).
        sensor: the flapping angle fed back, ``"a"`` or ``"b"`` (static).
    """

    m: ArrayLike
    g: ArrayLike
    I_x: ArrayLike
    I_y: ArrayLike
    I_z: ArrayLike
    h_m: ArrayLike
    h_t: ArrayLike
    l_t: ArrayLike
    K_beta: ArrayLike
    A_b: ArrayLike
    B_a: ArrayLike
    tau: ArrayLike
    C_m: ArrayLike
    D_m: ArrayLike
    C_t: ArrayLike
    D_t: ArrayLike
    K_m: ArrayLike
    B_m: ArrayLike
    K_t: ArrayLike
    B_t: ArrayLike
    A_lon: ArrayLike
    B_lat: ArrayLike
    k: ArrayLike
    beta: ArrayLike
    t_on: ArrayLike
    thrust_main: ArrayLike  # T_m (N) or u_m, per main_rule
    thrust_tail: ArrayLike  # T_t (N) or u_t, per tail_rule; unused for "trim"
    main_rule: str = eqx.field(static=True)  # "mg" | "T_m" | "u_m"
    tail_rule: str = eqx.field(static=True)  # "T_t" | "trim" | "u_t"
    channel: str = eqx.field(static=True)
    sensor: str = eqx.field(static=True)

    def __init__(self, **overrides: Any):
        unknown = [n for n in overrides if n not in PARAM_NAMES]
        if unknown:
            n = unknown[0]
            raise ValueError(f"unknown parameter {n!r}{did_you_mean(n, PARAM_NAMES)}")
        if "T_m" in overrides and "u_m" in overrides:
            raise ValueError("parameter 'T_m': give either T_m or u_m, not both")
        if "T_t" in overrides and "u_t" in overrides:
            raise ValueError("parameter 'T_t': give either T_t or u_t, not both")
        channel = overrides.pop("channel", "u_lon")
        sensor = overrides.pop("sensor", "a")
        if channel not in CHANNELS:
            raise ValueError(
                f"parameter 'channel' must be one of {CHANNELS}, got {channel!r}"
            )
        if sensor not in SENSORS:
            raise ValueError(f"parameter 'sensor' must be one of {SENSORS}, got {sensor!r}")
        self.channel = channel
        self.sensor = sensor

        values = {k: v[0] for k, v in TABLE1.items()}
        values.update({k: v[0] for k, v in EXTRA_DEFAULTS.items()})
        for name in tuple(TABLE1) + tuple(EXTRA_DEFAULTS):
            if name in overrides:
                _check_value(name, overrides[name])
                values[name] = overrides[name]
        for name, val in values.items():
            setattr(self, name, val)

        if "u_m" in overrides:
            _check_value("u_m", overrides["u_m"])
            self.main_rule, self.thrust_main = "u_m", overrides["u_m"]
        elif "T_m" in overrides:
            _check_value("T_m", overrides["T_m"])
            self.main_rule, self.thrust_main = "T_m", overrides["T_m"]
        else:
            self.main_rule, self.thrust_main = "mg", 0.0

        T_t = overrides.get("T_t", TAIL_THRUST_DEFAULT)
        if "u_t" in overrides:
            _check_value("u_t", overrides["u_t"])
            self.tail_rule, self.thrust_tail = "u_t", overrides["u_t"]
        elif isinstance(T_t, str):
            if T_t != "trim":
                raise ValueError(f"parameter 'T_t' must be a number or 'trim', got {T_t!r}")
            self.tail_rule, self.thrust_tail = "trim", 0.0
        else:
            _check_value("T_t", T_t)
            self.tail_rule, self.thrust_tail = "T_t", T_t

    # Derived quantities (Eqs. 9, 10, 13).
    @property
    def T_m(self):
        """Main rotor thrust (N): ``m g`` (Eq. 13), given, or Eq. 10."""
        if self.main_rule == "mg":
            return self.m * self.g
        if self.main_rule == "u_m":
            return self.K_m * self.thrust_main + self.B_m
        return self.thrust_main

    @property
    def Q_m(self):
        """Main rotor drag torque, Eq. 9: ``C_m T_m^1.5 + D_m``."""
        return self.C_m * self.T_m**1.5 + self.D_m

    @property
    def T_t(self):
        """Tail rotor thrust (N): given, ``Q_m / l_t`` (Eq. 13), or Eq. 10."""
        if self.tail_rule == "trim":
            return self.Q_m / self.l_t
        if self.tail_rule == "u_t":
            return self.K_t * self.thrust_tail + self.B_t
        return self.thrust_tail

    @property
    def Q_t(self):
        """Tail rotor drag torque, Eq. 9: ``C_t T_t^1.5 + D_t``."""
        return self.C_t * self.T_t**1.5 + self.D_t

    def to_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild these parameters (thrust rules included)."""
        out: dict[str, Any] = {n: getattr(self, n) for n in tuple(TABLE1) + tuple(EXTRA_DEFAULTS)}
        if self.main_rule != "mg":
            out[self.main_rule] = self.thrust_main
        out[self.tail_rule if self.tail_rule != "trim" else "T_t"] = (
            "trim" if self.tail_rule == "trim" else self.thrust_tail
        )
        out["channel"] = self.channel
        out["sensor"] = self.sensor
        return out

    def replace(self, **overrides: Any) -> HeliParams:
        """A copy with some parameters changed, validated like the constructor."""
        base = self.to_dict()
        if "T_m" in overrides or "u_m" in overrides:
            base.pop("T_m", None), base.pop("u_m", None)
        if "T_t" in overrides or "u_t" in overrides:
            base.pop("T_t", None), base.pop("u_t", None)
        return HeliParams(**{**base, **overrides})

    def describe(self) -> dict[str, float | str]:
        """Plain floats/strings of every parameter and derived thrust (scalar params)."""
        out: dict[str, float | str] = {}
        for n, v in self.to_dict().items():
            out[n] = v if isinstance(v, str) else float(np.asarray(v))
        for n in ("T_m", "T_t", "Q_m", "Q_t"):
            out[n] = float(np.asarray(getattr(self, n)))
        return out


def as_arrays(tree: Any) -> Any:
    """Python numbers among ``tree``'s leaves as float64 arrays.

    ``eqx.filter_jit`` treats a Python number as static, so a field's parameters
    given as floats compile one program per value; as arrays, one compiled
    program serves every value (a report's 28 equilibrium searches compiled 28
    times before).
    """
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, float) if isinstance(x, (int, float)) else x, tree)


def batch_axes(tree: Any) -> Any:
    """``in_axes`` for ``jax.vmap``: 0 for every leaf with a leading axis, None for scalars.

    ``jax.vmap(vector_field, in_axes=(None, 0, batch_axes(p)))`` maps over the
    parameters that were given as arrays, e.g. ``HeliParams(I_y=jnp.linspace(...))``.

    Arguments:
        tree: any PyTree, e.g. a :class:`HeliParams`.
    """
    return jax.tree_util.tree_map(lambda x: 0 if jnp.ndim(x) > 0 else None, tree)


def control_input(t: ArrayLike, y: Float[Array, " 5"], params: HeliParams):
    """Eq. 18/19: ``u = -k tanh(beta * x)`` with x the sensed flapping angle, for t >= t_on."""
    if isinstance(params.k, (int, float)) and params.k == 0:
        # A literal zero gain (not a traced or swept one): the open loop, with
        # no tanh to evaluate and no dependence on t. Bitwise the same as the
        # traced k = 0, whose u = -0 * tanh(...) = +-0 adds nothing.
        return 0.0
    x = y[3] if params.sensor == "a" else y[4]
    u = -params.k * jnp.tanh(params.beta * x)
    return jnp.where(t >= params.t_on, u, 0.0)


def vector_field(t: ArrayLike, y: Float[Array, " 5"], params: HeliParams) -> Float[Array, " 5"]:
    """Eq. 12 (open loop) and Eq. 16 with Eq. 19 feedback, in diffrax's ``f(t, y, args)``.

    ``y = (omega_x, omega_y, omega_z, a, b)``. Pure and jittable; vmap over
    ``y`` and over any numeric leaf of ``params``.

    Arguments:
        t: the time (the feedback of Eq. 19 acts from ``params.t_on``).
        y: the state.
        params: a :class:`HeliParams`.
    """
    p = params
    wx, wy, wz, a, b = y[0], y[1], y[2], y[3], y[4]
    sa, ca, sb, cb = jnp.sin(a), jnp.cos(a), jnp.sin(b), jnp.cos(b)
    T_m, T_t, Q_m = p.T_m, p.T_t, p.Q_m
    Q_t = p.C_t * T_t**1.5 + p.D_t
    stiff = p.K_beta + p.h_m * T_m
    # Multiply by reciprocals rather than divide: XLA rewrites a division by a
    # shared scalar into this multiplication but keeps a per-lane division, so
    # a point would round differently alone and inside a parameter sweep.
    inv_x, inv_y, inv_z, inv_tau = 1.0 / p.I_x, 1.0 / p.I_y, 1.0 / p.I_z, 1.0 / p.tau
    dwx = ((p.I_y - p.I_z) * wy * wz + stiff * sb - Q_m * sa * cb - p.h_t * T_t) * inv_x
    dwy = ((p.I_z - p.I_x) * wx * wz + stiff * sa + Q_m * sb * ca - Q_t) * inv_y
    dwz = ((p.I_x - p.I_y) * wx * wy - Q_m * ca * cb + p.l_t * T_t) * inv_z
    da = -wy - a * inv_tau + p.A_b * b
    db = -wx - b * inv_tau + p.B_a * a
    u = control_input(t, y, p)
    if isinstance(u, float):  # the open loop: a literal k = 0
        pass
    elif p.channel == "u_lon":
        da = da + p.A_lon * u
    else:
        db = db + p.B_lat * u
    return jnp.stack([dwx, dwy, dwz, da, db])


def euler_rates(euler: Float[Array, " 3"], omega: Float[Array, " 3"]) -> Float[Array, " 3"]:
    """Eq. 5: ZYX Euler-angle rates ``Psi(Theta) omega``. Singular at theta = +-pi/2.

    Arguments:
        euler: the angles (phi, theta, psi).
        omega: the body rates (omega_x, omega_y, omega_z).
    """
    phi, theta = euler[0], euler[1]
    sphi, cphi = jnp.sin(phi), jnp.cos(phi)
    ttheta, ctheta = jnp.tan(theta), jnp.cos(theta)
    wx, wy, wz = omega[0], omega[1], omega[2]
    return jnp.stack(
        [
            wx + sphi * ttheta * wy + cphi * ttheta * wz,
            cphi * wy - sphi * wz,
            (sphi * wy + cphi * wz) / ctheta,
        ]
    )


def vector_field_euler(t: ArrayLike, y: Float[Array, " 8"], params: HeliParams) -> Float[Array, " 8"]:
    """Eq. 12/16 extended by Eq. 5: ``y = (omega_x, omega_y, omega_z, a, b, phi, theta, psi)``.

    Arguments:
        t: the time.
        y: the state and the Euler angles.
        params: a :class:`HeliParams`.
    """
    dy = vector_field(t, y[:5], params)
    return jnp.concatenate([dy, euler_rates(y[5:], y[:3])])


def divergence(params: HeliParams) -> float:
    """Exact divergence of Eq. 12 (Eq. 14): ``-2 / tau``; valid for k = 0.

    Arguments:
        params: a :class:`HeliParams`.
    """
    return -2.0 / params.tau


def parse_state(value: Any, name: str = "y0", n: int = 5) -> np.ndarray:
    """Validate an initial state: n finite numbers, with a one-line error naming ``name``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        names = (STATE_NAMES + EULER_NAMES)[:n]
        raise ValueError(f"{name} must have {n} components {names}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr

