"""Per-lane outcome codes shared by every batched computation.

Batched code never raises for one bad lane: it returns one of these per point
and the caller decides (diffrax's ``throw=False`` and ``result``).
"""

from __future__ import annotations

import enum


class Status(enum.IntEnum):
    OK = 0
    NONFINITE = 1  # the state or a tangent became inf/NaN
    ESCAPED = 2  # |y|_inf exceeded the escape bound: the orbit blows up
    MAX_STEPS = 3  # the adaptive solver ran out of steps
    SOLVER_FAILED = 4  # any other solver failure (step size underflow, ...)

    @classmethod
    def describe(cls, code: int) -> str:
        return cls(int(code)).name.lower()
