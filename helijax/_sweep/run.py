"""Running a sweep: tiles through an executor into the store, resumable, with progress and a clean stop on a signal.
"""

from __future__ import annotations


import dataclasses
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from .._system import HELICOPTER_KEY
from .._errors import SweepError
from .provenance import _now, check_output_path, provenance
from .derived import _has_derived, basin_outputs, ensemble_outputs
from .spec import SweepSpec
from .tiles import TileRunner, _variables

class _StopFlag:
    """Ctrl-C stops after the current tile; a second Ctrl-C stops at once."""

    def __init__(self):
        self.stop = False
        self._old = None

    def __enter__(self):
        import threading

        # signal handlers can only be installed from the main thread.
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.stop:
            raise KeyboardInterrupt
        self.stop = True
        print("\nhelijax: stopping after the current tile (Ctrl-C again to stop now)...", file=sys.stderr)

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def run_sweep(
    spec: SweepSpec,
    out: str,
    *,
    resume: bool = False,
    progress: bool = True,
    config_text: str | None = None,
    executor: Callable[[TileRunner, Sequence[tuple[int, np.ndarray]]], Iterator[tuple[int, dict]]] | None = None,
    log: str | None = None,
) -> dict[str, Any]:
    """Run ``spec`` into the HDF5 file ``out``; returns a summary dict.

    With ``resume``, an existing file's pending tiles are computed and the
    finished ones kept; a file whose config differs is refused. Every tile is
    journalled (fsync'd, renamed) as it finishes, so a crash, even inside a
    write, loses at most the tiles in flight (see ``_store``). Ctrl-C stops after the current tile and leaves a resumable file.

    ``executor`` says where the tiles run: in this process by default, on a
    dask.distributed cluster with a :class:`helijax.DaskExecutor`; any callable
    ``(runner, todo) -> iterator of (tile, data)`` works. One with ``open() ->
    (name, workers)`` and ``close()`` is opened before the file is touched and
    closed at the end; its name and worker count go to the progress bar and
    the file's provenance. This process stays the only writer of the file.

    Arguments:
        spec: the sweep.
        out: the result file (HDF5); checked before any computation.
        resume: continue an existing file; without it an existing file is refused.
        progress: a progress bar on stderr; without it, the lines that ``log`` asks for.
        log: without a progress bar, "summary" (default; or the environment's ``HELIJAX_LOG``):
            a line at each quarter of the points and at the end; "tiles": a line per tile.
        config_text: the text stored as the file's ``config_text`` (default: the config as JSON).
        executor: where the tiles run (see above).
    """
    log = log or os.environ.get("HELIJAX_LOG") or "summary"
    if log not in LOG_LEVELS:
        raise SweepError(f"log must be one of {LOG_LEVELS}, got {log!r}")
    exists = check_output_path(out, resume=resume)
    ex = executor or _in_process
    if not hasattr(ex, "open"):
        return _run_sweep(spec, out, exists, progress, config_text, ex, getattr(ex, "name", "in-process"), 1, log)
    name, workers = ex.open()
    try:
        return _run_sweep(spec, out, exists, progress, config_text, ex, name, workers, log)
    finally:
        ex.close()


def _as_stored(spec: SweepSpec, out: str) -> SweepSpec:
    """A spec with the default outputs, resuming a file written before the default carried the evidence:
    the file's own outputs (a resume never changes what a file holds)."""
    from .._store import stored_config
    from .spec import OUTPUTS

    stored = stored_config(out) or {}
    if spec._default_outputs and stored.get("outputs") == list(OUTPUTS):
        print(f"helijax: {out} was written without the evidence outputs; resuming it as it was", file=sys.stderr)
        return dataclasses.replace(spec, outputs=OUTPUTS)
    return spec


def _run_sweep(spec, out, exists, progress, config_text, executor, executor_name, workers, log) -> dict[str, Any]:
    from .._store import Axis as StoreAxis
    from .._store import SweepStore

    if exists:
        spec = _as_stored(spec, out)
    runner = TileRunner(spec)
    config = spec.config()
    if exists:
        store = SweepStore.resume(out, config=config)
    else:
        model = spec.model
        axes = [StoreAxis(a.name, np.asarray(a.values), model.unit(a.name), model.long_name(a.name)) for a in spec.axes]
        if spec.ensemble is not None:
            axes.append(StoreAxis("member", np.arange(spec.ensemble.n), "1",
                                  "ensemble member (initial state: initial_state)"))
        extra = {
            "exponent": (np.arange(1, spec.k + 1), "1", "exponent index (1 = largest)"),
            "state": (list(model.state_names), "1",
                      "state component of Eq. 12" if model.config_name == HELICOPTER_KEY
                      else f"state component of {model.name}"),
            **({"peak": (np.arange(1, spec.evidence_spec().n_peaks + 1), "1", "spectral peak (1 = strongest)")}
               if spec.uses_evidence else {}),
        }
        attrs = {**provenance(executor_name, workers), "start_time": _now(), "sweep_name": spec.name,
                 "description": spec.description,
                 "equilibrium_states_json": json.dumps({k: list(v) for k, v in spec.equilibria.items()}),
                 **({"ensemble": spec.ensemble.describe()} if spec.ensemble is not None else {})}
        store = SweepStore.create(out, axes=axes, variables=_variables(spec), extra_coords=extra,
                                  tile_size=runner.tile_size, config=config,
                                  config_text=config_text or json.dumps(config, indent=2, sort_keys=True),
                                  attrs=attrs)
    names = {v.name for v in _variables(spec)}
    t0 = time.perf_counter()
    done_points = 0
    interrupted = False
    with store, _StopFlag() as flag:
        store.begin_run(executor_name, workers)
        if _has_derived(config):
            store.require_derived()
        pending = store.pending()
        todo = [(t, np.arange(*store.tile_range(t))) for t in pending]
        total = sum(len(f) for _, f in todo)
        on = "" if executor_name == "in-process" else f" on {executor_name} ({workers} worker{'s' * (workers != 1)})"
        bar = _progress(total, spec.name + on, progress)
        lines = _TileLog(spec.name, total, log)
        if on and not progress:
            print(f"{spec.name}: {len(todo)} tiles{on}", file=sys.stderr, flush=True)
        adaptive = None
        tiles = executor(runner, todo) if spec.adaptive is None else iter(())
        try:
            if spec.adaptive is not None:
                from .adaptive import run_adaptive

                fills = {v.name: v.fill for v in _variables(spec)}
                if pending or not _has_derived(config) or not int(store.attr("complete", 0)):
                    adaptive = run_adaptive(spec, store, runner, executor, names, fills, flag, bar, progress, t0)
                else:  # finished: the rounds' point records are gone, and replaying the plan would recompute
                    # every round; the file's datasets, derived ones included, stand as written
                    adaptive = {"points": 0, "interrupted": False, "derived": None, "finished": True}
                done_points, interrupted = adaptive["points"], adaptive["interrupted"]
            for tile, data in tiles:
                store.write_tile(tile, {k: v for k, v in data.items() if k in names})
                done_points += len(data["regime"])
                bar.update(len(data["regime"]))
                if not progress:
                    lines.tile(tile, done_points, time.perf_counter() - t0)
                if flag.stop:
                    interrupted = True
                    break
        finally:
            bar.close()
            wall = time.perf_counter() - t0
            prev = float(store.attr("wall_time_s", 0.0))
            left = len(store.pending())
            # Not complete until the whole-sweep datasets are stored (below).
            store.set_attrs(wall_time_s=prev + wall, end_time=_now(),
                            complete=int(left == 0 and not _has_derived(config)))
        if adaptive is not None and adaptive.get("finished"):
            store.set_attrs(complete=1)
        elif left == 0 and _has_derived(config) and (adaptive is None or adaptive["derived"] is not None):
            datasets, coords = {}, {}
            if spec.ensemble is not None:
                datasets, coords = ensemble_outputs(config, store, spec.model)
            elif spec.adaptive is None or len([a for a in spec.axes if spec.axis_kind(a.name) == "state"]) == 2:
                datasets, coords = basin_outputs(config, store)
            if adaptive is not None:
                extra, more, attrs = adaptive["derived"]
                datasets, coords = {**datasets, **extra}, {**coords, **more}
                store.set_attrs(**{k: v for k, v in attrs.items() if not (isinstance(v, float) and v != v)})
            store.write_derived(datasets, coords)
            store.set_attrs(complete=1)
    return {"path": out, "points": done_points, "wall_s": wall, "complete": left == 0,
            "interrupted": interrupted, "tiles_left": left, "executor": executor_name, "workers": workers}


#: What a sweep without a progress bar prints (``run_sweep(log=...)``, ``--log-level``).
LOG_LEVELS = ("summary", "tiles")


class _TileLog:
    """Without a progress bar: a line per tile ("tiles"), or at each quarter of the points and at the end ("summary")."""

    def __init__(self, name: str, total: int, level: str):
        self.name, self.total, self.level, self.quarter = name, total, level, 0

    def tile(self, tile: int, done: int, wall: float) -> None:
        if self.level == "tiles":
            print(f"{self.name}: tile {tile} done ({done}/{self.total} points, {wall:.1f} s)", file=sys.stderr,
                  flush=True)
            return
        quarter = 4 * done // max(self.total, 1)
        if done == self.total or quarter > self.quarter:
            self.quarter = quarter
            eta = f", about {wall * (self.total - done) / done:.0f} s left" if 0 < done < self.total else ""
            print(f"{self.name}: {done}/{self.total} points ({100 * done / max(self.total, 1):.0f} %, {wall:.1f} s"
                  f"{eta})", file=sys.stderr, flush=True)


def _in_process(runner: TileRunner, todo):
    for tile, flat in todo:
        yield tile, runner(flat)


def _progress(total: int, name: str, enabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:  # progress is a convenience, never a requirement
        enabled = False
    if not enabled:
        class _Null:
            def update(self, n): ...
            def close(self): ...
        return _Null()
    return tqdm(total=total, desc=name, unit="pt", unit_scale=True, dynamic_ncols=True, smoothing=0.1)
