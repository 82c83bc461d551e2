"""Running an adaptive sweep: its rounds through the executor into the journal, then the file's tiles.

An adaptive sweep (``SweepSpec(adaptive=...)``: a :class:`~helijax._sweep.refinement.Refinement`
map or a :class:`~helijax._sweep.rounds.Sequential` ensemble) decides as it goes which lanes of
its grid to integrate. How that maps onto the store (the small extension it needed):

* each round is a set of flat lane indices of the **final** grid, cut into chunks of the
  runner's tile size; each chunk goes through the executor like a tile (the in-process loop or
  :class:`~helijax.DaskExecutor`: they take ``(key, flat indices)`` and never ask what a tile
  is) and comes back as a *point record* of the journal (:meth:`SweepStore.write_points`,
  checksummed, fsync'd, renamed: whole or not at all);
* the plans are deterministic functions of the outputs they were given, so a resumed run
  replays every round from the point records (computing nothing already there) and continues
  where the kill stopped it: the same rounds, the same file;
* once the plan is finished, the file's ordinary tiles are written: computed lanes with their
  own outputs, inherited map points with their block's corner's outputs, un-run members with
  the fill; then the whole-sweep datasets (``computed``, ``level``, ``refinement_guard``, or
  ``members_used``, ``sequential_verdict``, next to the ensemble's or basin's own). So every
  reader sees an ordinary regular grid, and a running sweep reads live from its journal
  (:func:`helijax.load` shows the point records at their places).
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from .refinement import MapPlan, Refinement
from .rounds import EnsemblePlan


def make_plan(spec):
    if isinstance(spec.adaptive, Refinement):
        return MapPlan(spec.adaptive, spec.shape)
    return EnsemblePlan(spec.adaptive, spec.shape, spec.ensemble.n, values=[a.values for a in spec.axes])


class _Computed:
    """The lanes computed so far (journal and this run), sparse: flat index -> row of the arrays."""

    def __init__(self, n_lanes: int, flat: np.ndarray, data: dict[str, np.ndarray]):
        self.row = np.full(n_lanes, -1, np.int64)
        self.row[flat] = np.arange(flat.size)
        self.parts = {k: [v] for k, v in data.items()}
        self.size = int(flat.size)
        self._cat: dict[str, np.ndarray] | None = None

    def add(self, flat: np.ndarray, data: dict[str, np.ndarray]) -> None:
        self.row[flat] = self.size + np.arange(flat.size)
        self.size += int(flat.size)
        for k in self.parts:
            self.parts[k].append(np.asarray(data[k]))
        self._cat = None

    def arrays(self) -> dict[str, np.ndarray]:
        if self._cat is None:
            self._cat = {k: np.concatenate(v) if len(v) > 1 else v[0] for k, v in self.parts.items()}
            self.parts = {k: [v] for k, v in self._cat.items()}
        return self._cat

    def gather(self, flat: np.ndarray, fills: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
        rows = self.row[flat]
        out = {}
        for k, v in self.arrays().items():
            if fills is None:
                out[k] = v[rows]
            else:
                g = v[np.maximum(rows, 0)] if v.shape[0] else np.zeros((rows.size, *v.shape[1:]), v.dtype)
                miss = rows < 0
                if miss.any():
                    g = g.copy()
                    g[miss] = fills[k]
                out[k] = g
        return out


def progress_text(plan, rnd: int, done: int, todo: int, computed: int) -> str:
    """Where an adaptive sweep stands, for ``helijax status`` (stored as the ``adaptive_progress`` attribute)."""
    if isinstance(plan, MapPlan):
        steps = sorted({max(s // 2 ** rnd, 1) for s in plan.r.strides(plan.nd)})
        step = " x ".join(map(str, steps))
        where = (f"refinement round {rnd} (level {min(rnd, plan.L)} of {plan.L}: cells of {step} steps)"
                 if rnd else f"refinement round 0 (the coarse grid, every {step}-th point)")
        total = f"{computed}/{plan.n} grid points computed so far ({100 * computed / max(plan.n, 1):.1f} %)"
    else:
        n = plan.rule.ns[min(rnd, len(plan.rule.ns) - 1)]
        where = (f"sequential look {rnd + 1} of {len(plan.rule.ns)} (members up to {n} of {plan.M}, "
                 f"{int(np.sum(plan.open))} of {plan.P} cells still open)")
        total = f"{computed}/{plan.P * plan.M} members run so far ({100 * computed / max(plan.P * plan.M, 1):.1f} %)"
    return f"{where}: {done}/{todo} lanes of this round done; {total}"


def _progress_attr(store, plan, rnd: int, done: int, todo: int, computed: int) -> None:
    store.set_attrs(adaptive_progress=progress_text(plan, rnd, done, todo, computed))


def run_adaptive(spec, store, runner, executor, names: set[str], fills: dict[str, Any], flag, bar,
                 progress: bool, t0: float) -> dict[str, Any]:
    """Compute the plan's rounds (resuming from the journal), then write every pending tile.

    Returns ``{"points": lanes computed in this run, "interrupted": bool, "derived": (datasets,
    coords, attrs) or None}``; the derived part is None where the run stopped before the end.
    """
    keys, flat0, data0 = store.read_points()
    have = _Computed(spec.n_lanes, flat0, data0)
    next_key = (max(keys) + 1) if keys else 0
    plan = make_plan(spec)
    done, rnd = 0, 0
    while True:
        want = plan.next_round()
        if want is None:
            break
        todo = want[have.row[want] < 0]
        ts = runner.tile_size
        jobs = [(next_key + i, todo[a:a + ts]) for i, a in enumerate(range(0, todo.size, ts))]
        next_key += len(jobs)
        chunk = dict(jobs)
        in_round = 0
        _progress_attr(store, plan, rnd, in_round, int(todo.size), have.size)
        for key, data in executor(runner, jobs):
            flat = chunk[key]
            data = {k: v for k, v in data.items() if k in names}
            store.write_points(key, flat, data)
            have.add(flat, data)
            done += flat.size
            in_round += flat.size
            _progress_attr(store, plan, rnd, in_round, int(todo.size), have.size)
            bar.update(flat.size)
            if not progress:
                print(f"{spec.name}: round {rnd} points {key} done ({flat.size} lanes, {done} this run, "
                      f"{time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
            if flag.stop:
                return {"points": done, "interrupted": True, "derived": None}
        plan.take(want, have.gather(want))
        rnd += 1
    src = plan.source()
    for tile in store.pending():
        a, b = store.tile_range(tile)
        s = src[a:b]
        rows = have.row[np.maximum(s, 0)]
        rows[s < 0] = -1
        data = {}
        arrays = have.arrays()
        for k, v in arrays.items():
            g = v[np.maximum(rows, 0)] if v.shape[0] else np.zeros((b - a, *v.shape[1:]), v.dtype)
            if np.any(rows < 0):
                g = g.copy()
                g[rows < 0] = fills[k]
            data[k] = g
        store.write_tile(tile, data)
        if flag.stop and store.pending():
            return {"points": done, "interrupted": True, "derived": None}
    return {"points": done, "interrupted": False, "derived": plan.derived(tuple(a.name for a in spec.axes))}
