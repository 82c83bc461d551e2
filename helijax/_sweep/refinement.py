"""Adaptive maps (issue 27): a coarse grid first, then refinement only where neighbouring points differ.

:class:`Refinement` is the option (``SweepSpec(adaptive=hj.Refinement(...))``); :class:`MapPlan`
is the refinement itself, pure NumPy over flat indices of the final grid, so that the driver
(:mod:`helijax._sweep.adaptive`) can run its rounds through any executor and the journal.

The grid is the sweep's own, at its final resolution; the plan decides which of its points
are integrated. Level 0 is every ``coarse``-th point of each axis (and the last), whose cells
(boxes between neighbouring computed points, closed: they share their edges) tile the grid.
Each round:

1. every leaf cell is checked: it is *uniform* when every computed point in it (its corners,
   and any point its refined neighbours or the guard computed on its edges or inside) has the
   same label (``compare="regime"`` or ``"attractor"``), or, for an output, when the values
   span at most ``tolerance`` (NaN only matches NaN). A cell that is not uniform is split in
   two along every axis longer than one step (a quadtree in 2-D), and its children's corners
   are computed in the next round.
2. a cell found uniform for the first time gets a guard: each of its points not computed is
   computed with probability ``guard`` (a seeded draw per round). A guard point that differs
   from the cell makes the cell non-uniform, so the next round splits it: islands the corners
   missed are found where the guard lands on them, and the share of guard points that
   differed is stored per round (``refinement_guard``), so the file says how sure it is.

It stops when a round splits nothing and guards nothing. Every point not computed lies in a
uniform leaf and takes every output of that leaf's nearest corner (a computed point); the
file then holds the regular grid, with ``computed`` (0 inherited, 1 computed, 2 computed as a
guard sample) and ``level`` (computed: the round that computed it, 0 = coarse grid; inherited:
the level of the block it inherited from, whose edge is ``coarse / 2**level`` steps).

Why corners plus every computed point, and re-checking every leaf each round: a thin feature
that crosses a cell's edge between two equal corners is seen by the neighbour that refined
along that edge, and then splits this cell too. Why a random guard rather than a fixed
stencil: an island smaller than the coarse cell is invisible to any rule that reads only
corners; a random sample finds a fraction of them proportional to their area, and its
mismatch share estimates how much of the inherited area is wrong (the stored number).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._errors import SweepError

#: Outputs whose values a refinement can compare with a tolerance (float outputs of one orbit).
COMPARABLE = ("lyapunov", "kaplan_yorke", "max_abs", "omega_growth", "final_state")
#: The label comparisons.
LABELS = ("regime", "attractor")


@dataclasses.dataclass(frozen=True)
class Refinement:
    """Refine a 1-D or 2-D map only where it changes (module docstring).

    Arguments:
        coarse: the coarse grid's step, in points of the final grid (an int >= 2, or one per
            axis): every ``coarse``-th point of each axis, and its last, are computed first.
            The sweep's axes give the final resolution.
        compare: what neighbouring points must share for a block to be inherited: ``"regime"``,
            ``"attractor"`` (the regime and the known equilibrium reached: a basin map), or a
            float output (:data:`COMPARABLE`), which then needs ``tolerance``.
        tolerance: for an output, the largest spread of its values (every component) inside a
            uniform block; 0 for the labels.
        guard: the share of each newly inherited block's points computed as a check (0..0.5).
        seed: the guard's draw.
    """

    coarse: int | tuple[int, ...] = 8
    compare: str = "regime"
    tolerance: float = 0.0
    guard: float = 0.02
    seed: int = 0

    def __post_init__(self):
        c = self.coarse
        cs = tuple(c) if isinstance(c, (tuple, list)) else (c,)
        if not cs or any(isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 2 for x in cs):
            raise SweepError(f"Refinement coarse must be an integer >= 2 (or one per axis), got {c!r}")
        object.__setattr__(self, "coarse", tuple(int(x) for x in cs) if isinstance(c, (tuple, list)) else int(c))
        if not isinstance(self.compare, str):
            raise SweepError(f"Refinement compare must be 'regime', 'attractor' or an output name, got {self.compare!r}")
        tol = self.tolerance
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol < 0:
            raise SweepError(f"Refinement tolerance must be a finite number >= 0, got {tol!r}")
        object.__setattr__(self, "tolerance", float(tol))
        g = self.guard
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not 0.0 <= g <= 0.5:
            raise SweepError(f"Refinement guard must be a share in [0, 0.5], got {g!r}")
        object.__setattr__(self, "guard", float(g))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise SweepError(f"Refinement seed must be an integer >= 0, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "refinement", "coarse": list(self.coarse) if isinstance(self.coarse, tuple) else self.coarse,
                "compare": self.compare, "tolerance": self.tolerance, "guard": self.guard, "seed": self.seed}

    def strides(self, ndim: int) -> tuple[int, ...]:
        if isinstance(self.coarse, tuple):
            if len(self.coarse) != ndim:
                raise SweepError(f"Refinement coarse has {len(self.coarse)} steps for a map of {ndim} axes")
            return self.coarse
        return (self.coarse,) * ndim

    def check(self, spec) -> None:
        """One-line errors, before any computation, for a refinement this sweep cannot take."""
        if spec.ensemble is not None:
            raise SweepError("a Refinement refines maps of one orbit per point; an ensemble's members are "
                             "sampled adaptively with adaptive=hj.Sequential(...)")
        if len(spec.axes) > 2:
            raise SweepError(f"a Refinement refines 1-D and 2-D maps; this sweep has {len(spec.axes)} axes")
        for a, s in zip(spec.axes, self.strides(len(spec.axes))):
            v = np.asarray(a.values, float)
            if v.size < s + 1:
                raise SweepError(f"Refinement: axis {a.name!r} is not a grid to refine: {v.size} points, fewer than "
                                 f"the coarse step {s} + 1")
            d = np.diff(v)
            if not np.allclose(d, d[0], rtol=1e-6, atol=0.0):
                raise SweepError(f"Refinement: axis {a.name!r} is not an evenly spaced grid (steps {d.min():.3g} .. "
                                 f"{d.max():.3g}); refinement needs neighbours at equal distances (Axis.linspace)")
        c = self.compare
        if c in LABELS:
            if self.tolerance != 0:
                raise SweepError(f"Refinement compare={c!r} compares labels: tolerance must be 0, got {self.tolerance}")
            if "regime" not in spec.outputs:
                raise SweepError(f"Refinement compare={c!r} needs the 'regime' output")
            if c == "attractor" and ("equilibrium" not in spec.outputs or not spec.equilibria):
                raise SweepError("Refinement compare='attractor' needs known equilibria (SweepSpec(equilibria=...)) "
                                 "and the 'equilibrium' output")
            return
        if c not in COMPARABLE:
            raise SweepError(f"Refinement cannot compare output {c!r}: compare 'regime', 'attractor' or a float output "
                             f"of one orbit with a tolerance, one of {COMPARABLE}")
        if c not in spec.outputs:
            raise SweepError(f"Refinement compare={c!r}: the sweep does not store that output")
        if self.tolerance <= 0:
            raise SweepError(f"Refinement compare={c!r} needs a tolerance > 0 (the spread allowed inside a block)")


def refinement_from(value: Any) -> Any:
    """A :class:`Refinement` or :class:`~helijax._sweep.rounds.Sequential` from itself or its plain data."""
    if isinstance(value, Mapping):
        d = dict(value)
        kind = d.pop("kind", None)
        if kind == "refinement":
            if isinstance(d.get("coarse"), list):
                d["coarse"] = tuple(d["coarse"])
            return Refinement(**d)
        if kind == "sequential":
            from .rounds import Sequential

            if isinstance(d.get("outcome"), list):
                d["outcome"] = tuple(d["outcome"])
            if "full_at" in d:
                d["full_at"] = tuple(tuple(p) for p in d["full_at"])
            return Sequential(**d)
        raise SweepError(f"adaptive: unknown kind {kind!r} (refinement or sequential)")
    return value


def compare_key(refinement: Refinement, data: Mapping[str, np.ndarray]) -> np.ndarray:
    """(points, c) floats that a uniform block must share (labels) or spread at most ``tolerance`` in."""
    c = refinement.compare
    if c == "regime":
        return np.asarray(data["regime"], float)[:, None]
    if c == "attractor":
        return (np.asarray(data["regime"], float) * 1000.0 + np.asarray(data["equilibrium"], float) + 1.0)[:, None]
    v = np.asarray(data[c], float)
    return v.reshape(v.shape[0], -1)


class _Axis:
    """One axis's hierarchy of breakpoints: level 0 every ``stride``-th index (and the last), each
    next level adds the midpoint of every interval longer than one step."""

    def __init__(self, n: int, stride: int):
        b = np.unique(np.r_[np.arange(0, n, stride), n - 1]) if n > 1 else np.array([0])
        self.levels = [b]
        while len(b) > 1 and np.any(np.diff(b) > 1):
            mid = (b[:-1] + b[1:]) // 2
            b = np.unique(np.r_[b, mid[np.diff(b) > 1]])
            self.levels.append(b)
        self.n = n

    def pad(self, L: int) -> None:
        while len(self.levels) < L + 1:
            self.levels.append(self.levels[-1])
        self.lo = [b[:-1] if len(b) > 1 else b for b in self.levels]
        self.hi = [b[1:] if len(b) > 1 else b for b in self.levels]
        idx = np.arange(self.n)
        self.owner = [np.clip(np.searchsorted(b, idx, "right") - 1, 0, len(lo) - 1)
                      for b, lo in zip(self.levels, self.lo)]
        # Children at the next level: the intervals there that start inside [lo, hi).
        self.child_first, self.child_n = [], []
        for lv in range(L):
            first = self.owner[lv + 1][self.lo[lv]]
            last = self.owner[lv + 1][np.maximum(self.hi[lv] - 1, self.lo[lv])]
            self.child_first.append(first)
            self.child_n.append(last - first + 1)


class MapPlan:
    """The rounds of an adaptive map over flat indices of the final grid (module docstring).

    ``next_round()`` gives the flat indices to compute (None: finished); ``take(flat, data)``
    receives their outputs. Deterministic: the same outputs give the same rounds, so a resumed
    run replays the rounds it finished from the journal and continues.
    """

    def __init__(self, refinement: Refinement, shape: tuple[int, ...]):
        self.r, self.shape = refinement, tuple(shape)
        self.nd = len(shape)
        self.axes = [_Axis(n, s) for n, s in zip(shape, refinement.strides(self.nd))]
        self.L = max(len(a.levels) - 1 for a in self.axes)
        for a in self.axes:
            a.pad(self.L)
        self.n = math.prod(shape)
        self.computed = np.zeros(self.n, np.int8)  # 0 not computed, 1 computed, 2 guard
        self.level = np.full(self.n, -1, np.int8)
        self.key: np.ndarray | None = None
        self.lattice = [tuple(len(a.lo[lv]) for a in self.axes) for lv in range(self.L + 1)]
        self.leaf = [np.zeros(s, bool) for s in self.lattice]
        self.leaf[0][...] = True
        self.checked = [np.zeros(s, bool) for s in self.lattice]
        self.leaf_level = np.zeros(self.n, np.int8)
        self.round = 0
        self.guard_rows: list[tuple[int, int, int]] = []  # (round, guard points, mismatches)
        self._pending: np.ndarray | None = np.ravel_multi_index(
            np.meshgrid(*[a.levels[0] for a in self.axes], indexing="ij"), shape).ravel()
        self._guard: np.ndarray = np.zeros(0, np.int64)
        self._done = False

    # -- the driver's interface ---------------------------------------------------
    def next_round(self) -> np.ndarray | None:
        if self._pending is None:
            self._plan()
        if self._done:
            return None
        return self._pending

    def take(self, flat: np.ndarray, data: Mapping[str, np.ndarray]) -> None:
        flat = np.asarray(flat, np.int64)
        key = compare_key(self.r, data)
        if self.key is None:
            self.key = np.full((self.n, key.shape[1]), np.nan)
        self.key[flat] = key
        self.computed[flat] = 1
        self.computed[self._guard] = 2
        self.level[flat] = self.round
        if self._guard.size:
            ref = self._corner_key(self._guard, lo=True)
            self.guard_rows.append((self.round, int(self._guard.size),
                                    int(np.sum(~self._same(self.key[self._guard], ref)))))
        self.round += 1
        self._pending, self._guard = None, np.zeros(0, np.int64)

    # -- the refinement -----------------------------------------------------------
    def _same(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        both_nan = np.isnan(a) & np.isnan(b)
        close = np.abs(a - b) <= self.r.tolerance
        return np.all(both_nan | close, axis=-1)

    def _cells_of(self, lv: int, idx: list[np.ndarray]) -> np.ndarray:
        return np.ravel_multi_index([a.owner[lv][i] for a, i in zip(self.axes, idx)], self.lattice[lv])

    def _uniform(self, lv: int) -> np.ndarray:
        """Per level-``lv`` cell: every computed point in the closed cell agrees (module docstring)."""
        pts = np.flatnonzero(self.computed > 0)
        idx = np.unravel_index(pts, self.shape)
        k = self.key[pts]
        size = math.prod(self.lattice[lv])
        c = k.shape[1]
        mx, mn = np.full((size, c), -np.inf), np.full((size, c), np.inf)
        nn, cnt = np.zeros(size, np.int64), np.zeros(size, np.int64)
        isn = np.any(np.isnan(k), axis=1)
        kk = np.where(np.isnan(k), 0.0, k)
        for off in np.ndindex(*(2,) * self.nd):
            shifted = [np.maximum(i - o, 0) for i, o in zip(idx, off)]
            cid = self._cells_of(lv, shifted)
            np.maximum.at(mx, cid[~isn], kk[~isn])
            np.minimum.at(mn, cid[~isn], kk[~isn])
            np.add.at(nn, cid, isn)
            np.add.at(cnt, cid, 1)
        spread_ok = np.all(mx - mn <= self.r.tolerance, axis=1) | (nn == cnt)
        return ((nn == 0) & spread_ok | (nn == cnt)).reshape(self.lattice[lv])

    def _plan(self) -> None:
        """Decide the next round: split the non-uniform leaves, guard the newly uniform ones; a split
        whose new corners are all computed already (by a guard) is followed by another at once."""
        while self._plan_once():
            pass

    def _plan_once(self) -> bool:
        """One decision; True where cells split but left nothing new to compute (decide again)."""
        new: list[np.ndarray] = []
        split_by_level: dict[int, np.ndarray] = {}
        guard_cells: dict[int, np.ndarray] = {}
        for lv in range(self.L - 1, -1, -1):  # top down, so this round's children are not checked this round
            if not self.leaf[lv].any():
                continue
            uni = self._uniform(lv)
            splittable = np.zeros(self.lattice[lv], bool)
            for d, a in enumerate(self.axes):
                long = (a.hi[lv] - a.lo[lv]) > 1
                sh = [1] * self.nd
                sh[d] = -1
                splittable |= long.reshape(sh)
            split = self.leaf[lv] & ~uni & splittable
            fresh = self.leaf[lv] & uni & splittable & ~self.checked[lv]
            self.checked[lv] |= fresh
            if fresh.any():
                guard_cells[lv] = fresh
            if not split.any():
                continue
            split_by_level[lv] = split
            cells = np.argwhere(split)
            self.leaf[lv][split] = False
            per_axis_children, per_axis_pts = [], []
            for d, a in enumerate(self.axes):
                k = cells[:, d]
                first, nchild = a.child_first[lv][k], a.child_n[lv][k]
                per_axis_children.append((first, nchild))
                lo, hi = a.lo[lv][k], a.hi[lv][k]
                per_axis_pts.append(np.stack([lo, (lo + hi) // 2, hi], 1))
            for off in np.ndindex(*(2,) * self.nd):
                ok = np.ones(len(cells), bool)
                ch = []
                for (first, nchild), o in zip(per_axis_children, off):
                    ok &= o < nchild
                    ch.append(first + o)
                self.leaf[lv + 1][tuple(c[ok] for c in ch)] = True
            grids = np.meshgrid(*[np.arange(3)] * self.nd, indexing="ij")
            sel = [per_axis_pts[d][:, grids[d].ravel()] for d in range(self.nd)]
            new.append(np.ravel_multi_index(sel, self.shape).ravel())
        # Points move to the leaves their split cells made.
        for lv, split in sorted(split_by_level.items()):
            pts = np.flatnonzero(self.leaf_level == lv)
            cid = self._cells_of(lv, list(np.unravel_index(pts, self.shape)))
            self.leaf_level[pts[split.ravel()[cid]]] = lv + 1
        guard = np.zeros(0, np.int64)
        if self.r.guard > 0 and guard_cells:
            u = np.random.default_rng([self.r.seed, self.round]).random(self.n)
            cand = np.flatnonzero((u < self.r.guard) & (self.computed == 0))
            keep = np.zeros(cand.size, bool)
            idx = list(np.unravel_index(cand, self.shape))
            ll = self.leaf_level[cand]
            for lv, fresh in guard_cells.items():
                at = ll == lv
                cid = self._cells_of(lv, [i[at] for i in idx])
                keep[np.flatnonzero(at)[fresh.ravel()[cid]]] = True
            guard = cand[keep]
        pts = np.unique(np.concatenate(new + [guard])) if new or guard.size else np.zeros(0, np.int64)
        pts = pts[self.computed[pts] == 0]
        if pts.size == 0:
            if split_by_level:
                return True
            self._done = True
            self._pending = np.zeros(0, np.int64)
            return False
        self._pending, self._guard = pts, np.intersect1d(guard, pts)
        return False

    def _leaf_bounds(self, flat: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        idx = list(np.unravel_index(flat, self.shape))
        ll = self.leaf_level[flat]
        lo = [np.zeros(flat.size, np.int64) for _ in idx]
        hi = [np.zeros(flat.size, np.int64) for _ in idx]
        for lv in np.unique(ll):
            at = ll == lv
            for d, a in enumerate(self.axes):
                k = a.owner[lv][idx[d][at]]
                lo[d][at], hi[d][at] = a.lo[lv][k], a.hi[lv][k]
        return idx, lo, hi

    def _corner_key(self, flat: np.ndarray, lo: bool = False) -> np.ndarray:
        return self.key[self._source(flat, lowest=lo)]

    def _source(self, flat: np.ndarray, lowest: bool = False) -> np.ndarray:
        """The computed corner of each point's leaf it inherits from: the nearest (ties: the lower)."""
        idx, lo, hi = self._leaf_bounds(flat)
        pick = [l if lowest else np.where(i - l <= h - i, l, h) for i, l, h in zip(idx, lo, hi)]
        return np.ravel_multi_index(pick, self.shape)

    # -- the result ---------------------------------------------------------------
    def source(self) -> np.ndarray:
        """Per point of the grid: the flat index whose outputs it stores (itself where computed)."""
        src = np.arange(self.n)
        todo = np.flatnonzero(self.computed == 0)
        if todo.size:
            src[todo] = self._source(todo)
            if np.any(self.computed[src[todo]] == 0):
                raise RuntimeError("adaptive map: an inherited point's corner was not computed")
        return src

    def derived(self, dims: tuple[str, ...]) -> tuple[dict[str, tuple], dict[str, tuple], dict[str, Any]]:
        """The ``computed`` and ``level`` maps, the guard per round, and the file attributes."""
        inherited = self.computed == 0
        level = self.level.copy()
        level[inherited] = self.leaf_level[inherited]
        rows = np.array(self.guard_rows, np.int64).reshape(-1, 3)
        g, m = int(rows[:, 1].sum()), int(rows[:, 2].sum())
        share = m / g if g else float("nan")
        r = self.r
        desc = (f"adaptive map: coarse step {r.coarse}, compare {r.compare}"
                + (f" within {r.tolerance:g}" if r.compare not in LABELS else "") + f", guard {r.guard:g}, seed {r.seed}")
        datasets = {
            "computed": (dims, self.computed.reshape(self.shape), {
                "units": "1", "long_name": "how the point's outputs were obtained",
                "flag_values": [0, 1, 2], "flag_meanings": "inherited computed guard",
                "description": desc + "; inherited points hold the outputs of their block's nearest computed "
                                      "corner (helijax._sweep.refinement)"}),
            "level": (dims, level.reshape(self.shape).astype(np.int8), {
                "units": "1", "long_name": "refinement round that computed the point (0: coarse grid), or for "
                                           "an inherited point the level of its block (edge coarse / 2**level)"}),
        }
        coords = {}
        if len(rows):
            coords["refinement_guard_round"] = (np.arange(len(rows), dtype=np.int64), "1", "guard sample (one per round that had one)")
            datasets["refinement_guard"] = (("refinement_guard_round", "guard_column"), rows, {
                "units": "1", "long_name": "guard samples per round: round, points computed, mismatches found"})
            coords["guard_column"] = (["round", "points", "mismatches"], "1", "column of refinement_guard")
        attrs = {"adaptive": desc, "adaptive_points_computed": int(np.sum(self.computed > 0)),
                 "adaptive_points_total": int(self.n), "adaptive_rounds": int(self.round),
                 "adaptive_guard_points": g, "adaptive_guard_mismatches": m,
                 "adaptive_guard_mismatch_share": share}
        return datasets, coords, attrs
