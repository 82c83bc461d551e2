"""Per-lane outcome codes shared by every batched computation.

Batched code never raises for one bad lane: it returns one of these per point
and the caller decides (diffrax's ``throw=False`` and ``result``).
"""

from __future__ import annotations

import enum


class FlagEnum(enum.IntEnum):
    """An integer code stored per point; files carry its CF ``flag_values`` and ``flag_meanings``."""

    @classmethod
    def flag_values(cls) -> list[int]:
        return [int(m) for m in cls]

    @classmethod
    def flag_meanings(cls) -> str:
        return " ".join(m.name.lower() for m in cls)

    @classmethod
    def flag_attrs(cls) -> dict[str, object]:
        """The CF attributes of a variable holding these codes."""
        return {"flag_values": cls.flag_values(), "flag_meanings": cls.flag_meanings()}


class Status(FlagEnum):
    """How a lane's integration ended."""

    OK = 0
    NONFINITE = 1  # the state or a tangent became inf/NaN
    ESCAPED = 2  # |y|_inf exceeded the escape bound: the orbit blows up
    MAX_STEPS = 3  # the adaptive solver ran out of steps
    SOLVER_FAILED = 4  # any other solver failure (step size underflow, ...)

    @classmethod
    def describe(cls, code: int) -> str:
        return cls(int(code)).name.lower()


class Exit(FlagEnum):
    """How a lane's Lyapunov run ended in the batch engine (only it exits early; see ``helijax.EarlyExit``)."""

    FULL_RUN = 0  # ran to t_transient + t_measure
    EQUILIBRIUM = 1  # converged to an equilibrium: the exponents are its Jacobian's eigenvalues' real parts
    UNBOUNDED_EARLY = 2  # run-away detected after part of t_measure (``blocks_used`` blocks)
