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
the fixed-size verdict on all members. A coordinate given as None means every value of that
axis (``full_at=[(7.0, None)]``: every cell at k = 7).

``pools`` (with ``outcome=None``) replace the claim at every cell by claims **pooled over groups
of cells**, the report's window and region claims: each pool is the cells whose first coordinate
lies in closed intervals (or, ``outside``, in none of them), and its claim is that the share of
the pooled runs ending in its regimes exceeds the threshold. Every cell of a pool runs the same
members, round by round, while the pool's claim is open; a cell of several pools runs while any
of them is open; a cell of none runs the first round only (no claim asks for more). The pooled
test (:func:`pooled_share`, :func:`pool_decision`) treats each member's runs over the pool's
cells as **one** draw: the pooled share p with Wilson's interval at n = the number of members,
Kish's effective size at its lower bound (the design effect at an intraclass correlation of 1).
So the rule's exact calibration, made for a binomial count of members (every member's runs
alike), holds where the members' runs agree across cells, and where they do not, a member's
share of hits varies less than a single Bernoulli draw and the test is conservative (shown by
simulation in ``tests/test_adaptive.py``: at p = theta the false-verdict rate is at most the
calibrated one for every intraclass correlation tried). With ``outcome=None`` and no pools,
every cell but the ``full_at`` ones runs the first round only: a fixed, smaller design where no
claim is made (the control's gains other than the paper's two).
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
from .._analysis.stats import wilson


#: A pool, normalised: (outcomes, intervals of the first axis, outside).
Pool = tuple


def _regimes(value, what: str) -> tuple[str, ...]:
    names = [r.name.lower() for r in Regime]
    outs = (value,) if isinstance(value, str) else tuple(value)
    bad = [o for o in outs if o not in names]
    if not outs or bad:
        raise SweepError(f"Sequential {what} {bad[0] if bad else outs!r} is not a regime; choose from {names}")
    return outs


def _pool(p) -> Pool:
    """A pool from ``{"outcome": ..., "within": [[lo, hi], ...], "outside": bool}`` or its tuple form."""
    if isinstance(p, Mapping):
        extra = set(p) - {"outcome", "within", "outside"}
        if extra:
            raise SweepError(f"Sequential pool: unknown key {sorted(extra)[0]!r} (outcome, within, outside)")
        if "outcome" not in p or "within" not in p:
            raise SweepError(f"Sequential pool needs an outcome and intervals (within), got {dict(p)!r}")
        outcome, within, outside = p["outcome"], p["within"], p.get("outside", False)
    else:
        try:
            outcome, within, outside = p
        except (TypeError, ValueError):
            raise SweepError(f"Sequential pool must be {{'outcome': ..., 'within': [[lo, hi], ...], 'outside': "
                             f"bool}}, got {p!r}") from None
    outs = _regimes(outcome, "pool outcome")
    try:
        iv = tuple((float(a), float(b)) for a, b in within)
    except (TypeError, ValueError):
        raise SweepError(f"Sequential pool intervals must be pairs [lo, hi] of the first axis, got {within!r}") \
            from None
    if not iv or any(not (math.isfinite(a) and math.isfinite(b) and a <= b) for a, b in iv):
        raise SweepError(f"Sequential pool intervals must be finite pairs with lo <= hi, got {[list(x) for x in iv]}")
    if not isinstance(outside, (bool, np.bool_)):
        raise SweepError(f"Sequential pool outside must be True or False, got {outside!r}")
    return tuple(sorted(outs)), iv, bool(outside)


def pool_mask(pool: Pool, x) -> np.ndarray:
    """Which values ``x`` of the first axis are in ``pool`` (closed intervals, the report's ``inside``)."""
    x = np.asarray(x, float)
    m = np.zeros(x.shape, bool)
    for lo, hi in pool[1]:
        m |= (x >= lo) & (x <= hi)
    return ~m if pool[2] else m


def pooled_share(hit: np.ndarray, valid: np.ndarray):
    """The pooled claim's statistic over (..., cells, members): ``(count, n, runs, hits)`` with n the members
    that count at some cell and count = p n, p the share of the counted runs that hit (module docstring:
    every member's runs are one draw). Leading axes are batches (the simulation test)."""
    h, ok = np.asarray(hit, bool), np.asarray(valid, bool)
    runs, hits = ok.sum(axis=(-2, -1)), (h & ok).sum(axis=(-2, -1))
    n = ok.any(axis=-2).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        count = np.where(runs > 0, hits / np.maximum(runs, 1) * n, 0.0)
    if count.ndim == 0:
        return float(count), float(n), int(runs), int(hits)
    return count, n.astype(float), runs, hits


def pool_decision(rule, hit: np.ndarray, valid: np.ndarray) -> tuple[int, int]:
    """The stopping rule replayed on a pool's (cells, members) outcomes, members in order: ``(verdict code,
    look)`` at the first look that decides (MIXED at the last look; OPEN while members are missing)."""
    for k, n in enumerate(rule.ns):
        if n > hit.shape[-1]:
            return OPEN, k
        count, m, _, _ = pooled_share(hit[:, :n], valid[:, :n])
        v = int(rule.decide(np.array([count]), np.array([m]), k)[0])
        if v != OPEN:
            return v, k
    return MIXED, len(rule.ns) - 1


@dataclasses.dataclass(frozen=True)
class Sequential:
    """Sample an ensemble in rounds until each cell's claim ``P(outcome) > threshold`` is decided.

    Arguments:
        outcome: the claimed regime, or several (a member counts where it ends in one of them,
            by :func:`~helijax._analysis.regimes.member_outcomes`, the report's rule); None with
            ``pools`` (or for a fixed first round everywhere but ``full_at``).
        threshold: theta of the claim, in (0, 1) (the report's "most likely": 1/2).
        first: members of the first round at every cell (>= 1, at most the ensemble's n).
        step: members added per later round at the cells still open (>= 1).
        alpha: the false-verdict rate the rule is calibrated to (0 < alpha < 0.5).
        full_at: points (one coordinate per axis, None: every value) whose nearest cells run every
            member (module docstring).
        pools: claims pooled over groups of cells, each ``{"outcome": regime(s), "within": [[lo, hi],
            ...] of the first axis, "outside": False}`` (module docstring).
    """

    outcome: str | tuple[str, ...] | None = "chaotic"
    threshold: float = 0.5
    first: int = 6
    step: int = 6
    alpha: float = 0.05
    full_at: tuple[tuple[float | None, ...], ...] = ()
    pools: tuple[Pool, ...] = ()

    def __post_init__(self):
        try:
            pts = tuple(tuple(None if x is None else float(x) for x in p) for p in self.full_at)
        except (TypeError, ValueError):
            raise SweepError(f"Sequential full_at must be points (one number, or None for every value, per axis "
                             f"each), got {self.full_at!r}") from None
        if any(x is not None and not math.isfinite(x) for p in pts for x in p):
            raise SweepError(f"Sequential full_at points must be finite, got {list(pts)}")
        object.__setattr__(self, "full_at", pts)
        if isinstance(self.pools, (str, Mapping)):
            raise SweepError(f"Sequential pools must be a list of pools, got {self.pools!r}")
        object.__setattr__(self, "pools", tuple(_pool(p) for p in self.pools))
        if self.outcome is not None:
            outs = _regimes(self.outcome, "outcome")
            object.__setattr__(self, "outcome", outs[0] if len(outs) == 1 else outs)
            if self.pools:
                raise SweepError("Sequential: give outcome (a claim at every cell) or pools (claims pooled over "
                                 "cells), not both: pass outcome=None with pools")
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
        """The cell claim's regimes (empty without one)."""
        if self.outcome is None:
            return ()
        return (self.outcome,) if isinstance(self.outcome, str) else self.outcome

    def to_dict(self) -> dict[str, Any]:
        o = self.outcome
        return {"kind": "sequential", "outcome": o if o is None or isinstance(o, str) else list(o),
                "threshold": self.threshold, "first": self.first, "step": self.step, "alpha": self.alpha,
                **({"full_at": [list(p) for p in self.full_at]} if self.full_at else {}),
                **({"pools": [{"outcome": list(o), "within": [list(i) for i in iv], "outside": out}
                              for o, iv, out in self.pools]} if self.pools else {})}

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
        of the axes' ``values`` (one array per axis); a None coordinate takes every value of its axis."""
        shape = tuple(len(v) for v in values)
        cells = []
        for p in self.full_at:
            idx = [np.arange(len(v)) if x is None else np.array([int(np.argmin(np.abs(np.asarray(v, float) - x)))])
                   for v, x in zip(values, p)]
            cells.append(np.ravel_multi_index([g.ravel() for g in np.meshgrid(*idx, indexing="ij")], shape))
        return np.unique(np.concatenate(cells)).astype(np.int64) if cells else np.zeros(0, np.int64)

    def pool_cells(self, values) -> list[np.ndarray]:
        """Per pool: the flat indices of its cells (every cell whose first coordinate is in the pool)."""
        shape = tuple(len(v) for v in values)
        rest = math.prod(shape[1:])
        return [(np.flatnonzero(pool_mask(p, values[0]))[:, None] * rest + np.arange(rest)[None, :]).ravel()
                .astype(np.int64) for p in self.pools]

    def rule(self, budget: int):
        return stopping_rule(looks(self.first, self.step, budget), self.threshold, self.alpha)


class EnsemblePlan:
    """The rounds of a sequential ensemble over flat lane indices (``lane = point * M + member``).

    ``values`` (the axes' values) give the ``full_at`` cells and the pools' cells; ``fixed`` the
    ``full_at`` cells alone (a cell-claim plan)."""

    def __init__(self, seq: Sequential, shape: tuple[int, ...], members: int, fixed: np.ndarray | None = None,
                 values=None):
        self.seq, self.shape, self.M = seq, tuple(shape), int(members)
        if fixed is None and values is not None:
            fixed = seq.fixed_cells(values)
        self.fixed = np.zeros(0, np.int64) if fixed is None else np.asarray(fixed, np.int64)
        self.P = math.prod(shape)
        self.rule = seq.rule(self.M)
        self.codes = [int(Regime[o.upper()]) for o in seq.outcomes]
        if seq.pools and values is None:
            raise SweepError("Sequential pools need the axes' values to find their cells")
        self.pools = seq.pool_cells(values) if seq.pools else []
        self.pool_codes = [[int(Regime[o.upper()]) for o in p[0]] for p in seq.pools]
        # an empty pool has nothing to decide: MIXED at look -1 (the report has no grid point there)
        self.pool_verdict = np.array([OPEN if c.size else MIXED for c in self.pools], np.int8)
        self.pool_look = np.full(len(self.pools), -1, np.int64)
        self.count = np.zeros(self.P, np.int64)
        self.n = np.zeros(self.P, np.int64)
        self.verdict = np.full(self.P, OPEN, np.int8)
        self.used = np.zeros(self.P, np.int32)
        self.computed = np.zeros(self.P * self.M, bool)
        # per lane outcomes, kept for the pools' statistic only (a cell claim needs its counts alone)
        lanes = (self.P, self.M) if self.pools else (0, self.M)
        self.lane_code = np.full(lanes, -1, np.int16)
        self.lane_ok = np.zeros(lanes, bool)
        self.open = np.ones(self.P, bool)
        self.look = 0

    def next_round(self) -> np.ndarray | None:
        if self.look >= len(self.rule.ns):
            return None
        open_ = np.flatnonzero(self.open)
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
        if self.pools:
            self.lane_code.flat[flat] = codes
            self.lane_ok.flat[flat] = counted
        np.add.at(self.count, pt, counted & np.isin(codes, self.codes))
        np.add.at(self.n, pt, counted)
        self.computed[flat] = True
        cells = np.unique(pt)
        n_look = self.rule.ns[self.look]
        self.used[cells] = n_look
        if self.look == 0 and self.fixed.size:  # every member ran: decided now (the fixed-size verdict)
            f = self.fixed
            if self.codes:
                self.verdict[f] = fixed_verdict(self.count[f], self.n[f], self.seq.threshold)
            self.used[f] = self.M
            cells = np.setdiff1d(cells, f)
        if self.codes:
            v = self.rule.decide(self.count[cells], self.n[cells], self.look)
            stop = v != OPEN
            self.verdict[cells[stop]] = v[stop]
            self.open[:] = self.verdict == OPEN
        else:
            for i in np.flatnonzero(self.pool_verdict == OPEN):
                c = self.pools[i]
                hit = np.isin(self.lane_code[c, :n_look], self.pool_codes[i])
                count, m, _, _ = pooled_share(hit, self.lane_ok[c, :n_look])
                v = int(self.rule.decide(np.array([count]), np.array([m]), self.look)[0])
                if v != OPEN:
                    self.pool_verdict[i], self.pool_look[i] = v, self.look
            self.open[:] = False
            for i in np.flatnonzero(self.pool_verdict == OPEN):
                self.open[self.pools[i]] = True
        self.open[self.fixed] = False
        self.look += 1

    def source(self) -> np.ndarray:
        """Per lane: itself where it ran, else -1 (the fill)."""
        return np.where(self.computed, np.arange(self.P * self.M), -1)

    def pool_records(self) -> list[dict[str, Any]]:
        """Per pool: its claim, cells, and the rule's verdict with the look and members it stopped at."""
        out = []
        for i, ((outs, iv, outside), c, v, k) in enumerate(zip(self.seq.pools, self.pools, self.pool_verdict,
                                                               self.pool_look)):
            rec = {"outcome": list(outs), "within": [list(i) for i in iv], "outside": outside, "cells": int(c.size),
                   "verdict": int(v), "look": int(k), "members": int(self.rule.ns[k]) if k >= 0 else 0}
            if c.size and k >= 0:
                hit = np.isin(self.lane_code[c, :rec["members"]], self.pool_codes[i])
                count, m, runs, hits = pooled_share(hit, self.lane_ok[c, :rec["members"]])
                lo, hi = (float(x) for x in wilson(count, max(m, 1.0), self.rule.zs[k]))
                rec.update(runs=runs, hits=hits, n=int(m), low=lo, high=hi, z=float(self.rule.zs[k]))
            out.append(rec)
        return out

    def describe(self) -> str:
        s = self.seq
        if self.codes:
            desc = f"P({' or '.join(s.outcomes)}) > {s.threshold:g}: " + self.rule.describe()
        elif s.pools:
            claims = "; ".join(f"P({' or '.join(o)}) > {s.threshold:g} pooled over the cells "
                               f"{'outside' if out else 'inside'} {' and '.join(f'[{a:g}, {b:g}]' for a, b in iv)}"
                               for o, iv, out in s.pools)
            desc = (f"claims pooled over groups of cells ({claims}), each member's runs over a pool one draw: "
                    + self.rule.describe() + f"; cells in no pool ran the first {s.first} members only")
        else:
            desc = f"no claim: every cell ran the first {s.first} members only"
        if self.fixed.size:
            desc += (f"; {self.fixed.size} cells (full_at) ran every member as a fixed ensemble"
                     + (", their verdict the fixed-size rule's" if self.codes else ""))
        return desc

    def derived(self, dims: tuple[str, ...]) -> tuple[dict[str, tuple], dict[str, tuple], dict[str, Any]]:
        s = self.seq
        desc = self.describe()
        datasets = {
            "members_used": (dims, self.used.reshape(self.shape), {
                "units": "1", "long_name": "ensemble members run at the cell (the rest of the budget was not needed)",
                "description": desc}),
        }
        if self.codes:
            claim = " or ".join(s.outcomes)
            datasets["sequential_verdict"] = (dims, self.verdict.reshape(self.shape), {
                "units": "1", "long_name": f"the stopping rule's verdict on P({claim}) > {s.threshold:g}",
                "flag_values": [DIFFERS, MIXED, AGREES], "flag_meanings": "differs mixed agrees",
                "description": desc})
        total, budget = int(self.used.sum()), self.P * self.M
        attrs = {"adaptive": desc, "adaptive_members_run": total, "adaptive_members_budget": budget,
                 "adaptive_rounds": int(self.look)}
        if s.pools:
            import json

            attrs["sequential_pools_json"] = json.dumps(self.pool_records())
        return datasets, {}, attrs
