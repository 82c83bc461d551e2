"""Reading sweep files: xarray datasets, live snapshots of a running sweep, its status and ETA.
"""

from __future__ import annotations


import contextlib
import json
import math
import os
import time
from collections.abc import Mapping
from typing import Any

import h5py

from .journal import _Journal, _SKELETON, _read_points, _read_record
from .layout import FORMAT, StoreError, exists, journal_path
from .lock import _Lock, _is_lock_error, _lock_owner
from .recovery import _recover
from .runs import RUNS_FORMAT

def _open_xr(path: str, xr: Any, label: str) -> Any:
    """Read one HDF5 sweep or runs file into memory with xarray (ints keep dtype and fill)."""
    with h5py.File(path, "r") as f:
        if f.attrs.get("helijax_format") not in (FORMAT, RUNS_FORMAT):
            raise StoreError(f"{label} is not a helijax sweep file ({FORMAT}) or runs file ({RUNS_FORMAT})")
        names = json.loads(f.attrs["helijax_layout"])["variables"]
        names += json.loads(f.attrs.get("helijax_derived", "{}") or "{}").get("variables", [])
        ints = [v for v in names if v in f and f[v].dtype.kind in "iu"]
    with xr.open_dataset(path, engine="h5netcdf", mask_and_scale={v: False for v in ints},
                         decode_times=False, decode_timedelta=False) as ds:
        ds.load()
    for v in ints:
        if "_FillValue" in ds[v].attrs:
            ds[v].encoding["_FillValue"] = ds[v].attrs.pop("_FillValue")
    return ds


def _snapshot(path: str, xr: Any) -> Any:
    """A running sweep as it stands: the journal's skeleton with every finished tile filled in.

    Reads only files that are written whole (the skeleton, the records), never
    the HDF5 file the writer updates.
    """
    jr = _Journal.read(path, discard_damaged=False, verify=False)
    ds = _open_xr(os.path.join(jr.dir, _SKELETON), xr, path)
    done = jr.skeleton_done.copy()
    for tile, rec in jr.records.items():
        got = _read_record(rec)
        if got is None or got[0] != tile or set(got[1]) != set(jr.variables):
            continue  # damaged: the writer's next recovery drops it
        done[tile] = True
        start, stop = jr.tile_range(tile)
        for name, arr in got[1].items():
            ds[name].data.reshape(-1, *jr.variables[name][1])[start:stop] = arr
    # Point records (an adaptive sweep's levels, before its tiles are written): at their indices.
    for key, rec in sorted(jr.points.items()):
        got = _read_points(rec)
        if got is None or got[0] != key or set(got[2]) != set(jr.variables):
            continue
        for name, arr in got[2].items():
            ds[name].data.reshape(-1, *jr.variables[name][1])[got[1]] = arr
    ds["tile_done"].data[done] = 1
    for k, v in jr.run_attrs.items():
        ds.attrs[k] = v
    return ds


def load(path: str | os.PathLike) -> Any:
    """Read a sweep file or a runs file into memory as an ``xarray.Dataset`` and close it.

    Floats not yet computed read as their fill (NaN). Integer variables keep
    their dtype and fill value (e.g. int8 ``regime`` = -1 where not computed),
    with ``_FillValue`` moved to ``.encoding``; plain
    ``xarray.open_dataset(path, engine="h5netcdf")`` instead masks them to
    floats with NaN, as CF decoding does for any integer with ``_FillValue``.

    A sweep that is running reads as it stands (every finished tile, the
    rest fill), from its journal. An interrupted one is recovered first, as
    on resume, where this process may write it.

    Arguments:
        path: a sweep file or a runs file written by helijax.

    Returns:
        An ``xarray.Dataset``, in memory: named dimensions (the sweep's axes, ``exponent``, ``state``,
        ``member``, ...), every variable with ``units`` and ``long_name``, the provenance as attributes.
    """
    try:
        import h5netcdf  # noqa: F401
        import xarray as xr
    except ImportError as e:
        raise StoreError(f"loading a sweep needs xarray and h5netcdf ({e.name} is missing): "
                         "pip install xarray h5netcdf") from None
    path = os.fspath(path)
    if not exists(path):
        raise StoreError(f"cannot load {path}: no such file")
    for _ in range(3):
        try:
            if os.path.isdir(journal_path(path)):
                lock = _Lock(path)
                try:
                    lock.acquire(path)
                except StoreError:  # a live writer (or a read-only directory): read the journal
                    return _snapshot(path, xr)
                try:
                    jr = _recover(path)
                    if jr.finished():  # a writer died after its last tile: finish its work
                        jr.drop()
                    elif jr.points:  # results outside the tiles live in the journal only
                        return _snapshot(path, xr)
                except (StoreError, OSError):
                    return _snapshot(path, xr)
                finally:
                    lock.release()
            return _open_xr(path, xr, path)
        except FileNotFoundError:
            continue  # the writer dropped the journal (or renamed the file) meanwhile: read again
        except OSError as e:
            if _is_lock_error(e):
                continue  # the writer is updating the file this instant
            raise StoreError(f"cannot load {path}: {e}") from None
    raise StoreError(f"cannot load {path}: it kept changing under the reader")


def sweep_status(path: str | os.PathLike) -> dict[str, Any]:
    """Progress of a sweep file, running or not: tiles and points done, rate, ETA, executor, writer.

    The rate counts the tiles this run finished (journal record times) over
    the time since it started; the ETA assumes the pending tiles go at that rate.
    """
    path = os.fspath(path)
    if not exists(path):
        raise StoreError(f"no such file: {path}")
    try:
        return _sweep_status(path)
    except FileNotFoundError:  # the writer dropped the journal this instant: the file is complete
        return _sweep_status(path)


def _sweep_status(path: str) -> dict[str, Any]:
    now = time.time()
    run: dict[str, Any] = {}
    mtimes: list[float] = []
    if os.path.isdir(journal_path(path)):
        jr = _Journal.read(path, discard_damaged=False, verify=False)
        done, tile_size, shape = jr.done, jr.tile_size, jr.shape
        attrs = {**jr.root_attrs, **jr.run_attrs}
        with contextlib.suppress(FileNotFoundError, ValueError):
            with open(os.path.join(jr.dir, "run.json"), encoding="utf-8") as f:
                run = json.load(f)
        for rec in jr.records.values():
            with contextlib.suppress(FileNotFoundError):
                mtimes.append(os.stat(rec).st_mtime)
    else:
        try:
            with h5py.File(path, "r") as f:
                if f.attrs.get("helijax_format") != FORMAT:
                    raise StoreError(f"{path} is not a helijax sweep file ({FORMAT})")
                done = f["tile_done"][...] != 0
                tile_size = int(f.attrs["tile_size"])
                shape = tuple(int(f[a].shape[0]) for a in json.loads(f.attrs["helijax_layout"])["axes"])
                attrs = {k: f.attrs[k] for k in f.attrs}
        except OSError as e:
            raise StoreError(f"cannot read {path}: {e}") from None
    n_points = math.prod(shape)
    last = n_points - (len(done) - 1) * tile_size
    points = int(done[:-1].sum()) * tile_size + (last if done[-1] else 0)
    owner = _lock_owner(path)
    running = bool(owner and owner[2] is not False)
    if not (running and run.get("pid") == owner[0]):
        run = {}  # a previous run's record, or the writer is still recovering the file
    out: dict[str, Any] = {
        "path": path, "tiles_done": int(done.sum()), "n_tiles": len(done), "points_done": points,
        "n_points": n_points, "complete": bool(done.all()), "running": running,
        "writer": f"pid {owner[0]} on {owner[1]}" if owner else None,
        "executor": run["executor"] if run else str(attrs.get("executor", "unknown")),
        "workers": int(run["workers"] if run else attrs.get("workers", 1)),
        "rate_tiles_s": None, "eta_s": None, "rate_window_s": None, "rate_tiles": 0,
        # An adaptive sweep's rounds write no tiles until its plan is finished: where it stands instead.
        "adaptive": str(attrs["adaptive_progress"]) if "adaptive_progress" in attrs and not done.all() else None,
    }
    if run:
        new = sum(t >= run["start"] for t in mtimes)
        window = max(now - run["start"], 1e-9)
        out.update(rate_tiles=new, rate_window_s=window)
        if new:
            out["rate_tiles_s"] = new / window
            out["eta_s"] = (out["n_tiles"] - out["tiles_done"]) / out["rate_tiles_s"]
    return out


def _duration(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {sec:02d} s" if m else f"{sec} s"


def format_status(st: Mapping[str, Any]) -> str:
    """The lines ``helijax status`` prints for :func:`sweep_status`."""
    pct = 100.0 * st["points_done"] / st["n_points"]
    w = st["workers"]
    ex = f"{st['executor']} ({w} worker{'s' * (w != 1)})"
    if st["complete"]:
        state = "complete"
    elif st["running"]:
        state = f"running ({st['writer']}), executor {ex}"
    else:
        state = "interrupted: continue it with --resume"
    lines = [f"{st['path']}: {state}",
             f"progress: {st['tiles_done']}/{st['n_tiles']} tiles, {st['points_done']}/{st['n_points']} points "
             f"({pct:.1f} %)"]
    if st.get("adaptive"):
        lines.append(f"adaptive: {st['adaptive']}")
    if st["running"] and st["rate_window_s"] is None:
        lines.append("rate: the writer is starting or recovering the file; ETA unknown")
    elif st["running"]:
        if st["rate_tiles_s"]:
            lines.append(f"rate: {st['rate_tiles_s']:.3g} tiles/s ({st['rate_tiles']} tiles in the last "
                         f"{_duration(st['rate_window_s'])}); ETA {_duration(st['eta_s'])}, if the pending tiles "
                         "go at that rate")
        else:
            lines.append(f"rate: no tile finished yet in this run ({_duration(st['rate_window_s'])}); ETA unknown")
    elif not st["complete"]:
        lines.append(f"last executor: {ex}")
    else:
        lines.append(f"executor: {ex}")
    return "\n".join(lines)


def stored_config(path: str | os.PathLike) -> dict | None:
    """The config a helijax result file was written with, as a dict; None where ``path`` holds none.

    None: no such file, not HDF5, not a helijax sweep or runs file, or no
    readable config. Reads one attribute and closes the file (no JAX, no xarray).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        return None
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("helijax_format") not in (FORMAT, RUNS_FORMAT):
                return None
            return json.loads(f.attrs["config_json"])
    except (OSError, KeyError, ValueError):
        return None
