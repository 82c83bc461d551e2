"""Adaptive ensembles (issue 27): members sampled in rounds per cell until the cell's verdict is known.

:class:`Sequential` is the option (``SweepSpec(ensemble=hj.Ensemble(n=16, ...),
adaptive=hj.Sequential(outcome="chaotic", threshold=0.5))``): the ensemble's ``n`` is the
member budget; the first round runs ``first`` members at every cell, each later round ``step``
more at the cells still open, until the group-sequential Wilson rule
(:mod:`helijax._analysis.sequential`, calibrated exactly so that its false-verdict rate is at
most ``alpha`` at every p) excludes the threshold, or the budget is spent. Members are the
ensemble's own, in order: a cell that used 6 members used members 0..5 of the fixed ensemble.
:class:`EnsemblePlan` is the schedule over flat lane indices, pure NumPy, for the driver
(:mod:`helijax._sweep.adaptive`). The file holds every member slot; members not run hold the
fill (regime -1, not counted), ``members_used`` and ``sequential_verdict`` say per cell how
many ran and what the rule concluded.

``full_at`` names points (in axis units) whose nearest cells run the whole budget in the first
round, a fixed design chosen before any member ran: claims about those cells other than the
rule's own (another regime, another threshold) then read the fixed ensemble's members, with
the ordinary fixed-size interval (the report's Fig. 6d cells). Their ``sequential_verdict`` is
the fixed-size verdict on all members.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._errors import SweepError
from .._analysis.regimes import Regime, member_outcomes
from .._analysis.sequential import AGREES, DIFFERS, MIXED, OPEN, fixed_verdict, looks, stopping_rule


@dataclasses.dataclass(frozen=True)
class Sequential:
    """Sample an ensemble in rounds until each cell's claim ``P(outcome) > threshold`` is decided.

    Arguments:
        outcome: the claimed regime, or several (a member counts where it ends in one of them,
            by :func:`~helijax._analysis.regimes.member_outcomes`, the report's rule).
        threshold: theta of the claim, in (0, 1) (the report's "most likely": 1/2).
        first: members of the first round at every cell (>= 1, at most the ensemble's n).
        step: members added per later round at the cells still open (>= 1).
        alpha: the false-verdict rate the rule is calibrated to (0 < alpha < 0.5).
        full_at: points (one coordinate per axis) whose nearest cells run every member (module docstring).
    """

    outcome: str | tuple[str, ...] = "chaotic"
    threshold: float = 0.5
    first: int = 6
    step: int = 6
    alpha: float = 0.05
    full_at: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self):
        try:
            pts = tuple(tuple(float(x) for x in p) for p in self.full_at)
        except (TypeError, ValueError):
            raise SweepError(f"Sequential full_at must be points (one number per axis each), got {self.full_at!r}") \
                from None
        if any(not all(math.isfinite(x) for x in p) for p in pts):
            raise SweepError(f"Sequential full_at points must be finite, got {list(pts)}")
        object.__setattr__(self, "full_at", pts)
        names = [r.name.lower() for r in Regime]
        outs = (self.outcome,) if isinstance(self.outcome, str) else tuple(self.outcome)
        bad = [o for o in outs if o not in names]
        if not outs or bad:
            raise SweepError(f"Sequential outcome {bad[0] if bad else outs!r} is not a regime; choose from {names}")
        object.__setattr__(self, "outcome", outs[0] if len(outs) == 1 else outs)
        for name in ("first", "step"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise SweepError(f"Sequential {name} must be an integer >= 1, got {v!r}")
            object.__setattr__(self, name, int(v))
        t = self.threshold
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0.0 < t < 1.0:
            raise SweepError(f"Sequential threshold must lie in (0, 1), got {t!r}")
        object.__setattr__(self, "threshold", float(t))
        a = self.alpha
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 < a < 0.5:
            raise SweepError(f"Sequential alpha must lie in (0, 0.5), got {a!r}")
        object.__setattr__(self, "alpha", float(a))

    @property
    def outcomes(self) -> tuple[str, ...]:
        return (self.outcome,) if isinstance(self.outcome, str) else self.outcome

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "sequential", "outcome": self.outcome if isinstance(self.outcome, str) else list(self.outcome),
                "threshold": self.threshold, "first": self.first, "step": self.step, "alpha": self.alpha,
                **({"full_at": [list(p) for p in self.full_at]} if self.full_at else {})}

    def check(self, spec) -> None:
        """One-line errors before any computation."""
        if spec.ensemble is None:
            raise SweepError("Sequential samples an ensemble's members in rounds: give the sweep an "
                             "ensemble=hj.Ensemble(n=budget, ...)")
        if spec.ensemble.n < self.first:
            raise SweepError(f"Sequential: the member budget (ensemble n = {spec.ensemble.n}) is below the first "
                             f"round of {self.first} members")
        if "regime" not in spec.outputs:
            raise SweepError("Sequential needs the 'regime' output")
        for p in self.full_at:
            if len(p) != len(spec.axes):
                raise SweepError(f"Sequential full_at point {list(p)} has {len(p)} coordinates for a sweep of "
                                 f"{len(spec.axes)} axes")

    def fixed_cells(self, values) -> np.ndarray:
        """Flat indices of the cells nearest to ``full_at`` (the cells that run every member), on the grid
        of the axes' ``values`` (one array per axis)."""
        shape = tuple(len(v) for v in values)
        idx = [[int(np.argmin(np.abs(np.asarray(v, float) - x))) for v, x in zip(values, p)]
               for p in self.full_at]
        return np.unique([np.ravel_multi_index(i, shape) for i in idx]).astype(np.int64) if idx else \
            np.zeros(0, np.int64)

    def rule(self, budget: int):
        return stopping_rule(looks(self.first, self.step, budget), self.threshold, self.alpha)


class EnsemblePlan:
    """The rounds of a sequential ensemble over flat lane indices (``lane = point * M + member``)."""

    def __init__(self, seq: Sequential, shape: tuple[int, ...], members: int, fixed: np.ndarray | None = None):
        self.seq, self.shape, self.M = seq, tuple(shape), int(members)
        self.fixed = np.zeros(0, np.int64) if fixed is None else np.asarray(fixed, np.int64)
        self.P = math.prod(shape)
        self.rule = seq.rule(self.M)
        self.codes = [int(Regime[o.upper()]) for o in seq.outcomes]
        self.count = np.zeros(self.P, np.int64)
        self.n = np.zeros(self.P, np.int64)
        self.verdict = np.full(self.P, OPEN, np.int8)
        self.used = np.zeros(self.P, np.int32)
        self.computed = np.zeros(self.P * self.M, bool)
        self.look = 0

    def next_round(self) -> np.ndarray | None:
        if self.look >= len(self.rule.ns):
            return None
        open_ = np.flatnonzero(self.verdict == OPEN)
        if open_.size == 0:
            return None
        a = self.rule.ns[self.look - 1] if self.look else 0
        b = self.rule.ns[self.look]
        lanes = (open_[:, None] * self.M + np.arange(a, b)[None, :]).ravel()
        if self.look == 0 and self.fixed.size and b < self.M:  # the fixed cells' other members, in round 0
            rest = (self.fixed[:, None] * self.M + np.arange(b, self.M)[None, :]).ravel()
            lanes = np.sort(np.r_[lanes, rest])
        return lanes

    def take(self, flat: np.ndarray, data: Mapping[str, np.ndarray]) -> None:
        flat = np.asarray(flat, np.int64)
        codes, counted = member_outcomes(np.asarray(data["regime"]),
                                         None if "settled_regime" not in data else np.asarray(data["settled_regime"]))
        pt = flat // self.M
        np.add.at(self.count, pt, counted & np.isin(codes, self.codes))
        np.add.at(self.n, pt, counted)
        self.computed[flat] = True
        cells = np.unique(pt)
        if self.look == 0 and self.fixed.size:  # every member ran: the fixed-size verdict, decided now
            f = self.fixed
            self.verdict[f] = fixed_verdict(self.count[f], self.n[f], self.seq.threshold)
            self.used[f] = self.M
            cells = np.setdiff1d(cells, f)
        v = self.rule.decide(self.count[cells], self.n[cells], self.look)
        stop = v != OPEN
        self.verdict[cells[stop]] = v[stop]
        self.used[cells] = self.rule.ns[self.look]
        self.look += 1

    def source(self) -> np.ndarray:
        """Per lane: itself where it ran, else -1 (the fill)."""
        return np.where(self.computed, np.arange(self.P * self.M), -1)

    def derived(self, dims: tuple[str, ...]) -> tuple[dict[str, tuple], dict[str, tuple], dict[str, Any]]:
        s = self.seq
        claim = " or ".join(s.outcomes)
        desc = f"P({claim}) > {s.threshold:g}: " + self.rule.describe()
        if self.fixed.size:
            desc += (f"; {self.fixed.size} cells (full_at) ran every member as a fixed ensemble, their verdict "
                     "the fixed-size rule's")
        datasets = {
            "members_used": (dims, self.used.reshape(self.shape), {
                "units": "1", "long_name": "ensemble members run at the cell (the rest of the budget was not needed)",
                "description": desc}),
            "sequential_verdict": (dims, self.verdict.reshape(self.shape), {
                "units": "1", "long_name": f"the stopping rule's verdict on P({claim}) > {s.threshold:g}",
                "flag_values": [DIFFERS, MIXED, AGREES], "flag_meanings": "differs mixed agrees",
                "description": desc}),
        }
        total, budget = int(self.used.sum()), self.P * self.M
        attrs = {"adaptive": desc, "adaptive_members_run": total, "adaptive_members_budget": budget,
                 "adaptive_rounds": int(self.look)}
        return datasets, {}, attrs
