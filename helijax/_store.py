"""The HDF5 layer of a sweep: one self-describing, resumable file per sweep.

Deliberately free of JAX: it stores NumPy arrays, so results stay readable
(``h5py``, ``xarray``/``h5netcdf``, netCDF tools) without the engine.

Layout: every swept axis and every extra dimension is a 1-D coordinate
dataset made an HDF5 dimension scale and attached to the data variables, so
``xarray.open_dataset(path, engine="h5netcdf")`` sees named dimensions. A
``tile_done`` mask over the ``tile`` dimension records which tiles are
written; a tile's data are written before its mask entry and the file is
flushed after each tile, so a process killed *between* tiles leaves a file
whose completed tiles are intact. HDF5 has no journal: a kill *during* a tile
write, or a power loss before the OS wrote its cache, may damage the file.
SWMR is not used: a crashed SWMR writer leaves flags that block reopening.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import socket
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import h5py
import numpy as np

FORMAT = "helijax-sweep-1"
_RESERVED = ("config_json", "config_hash", "config_text", "tile_size", "n_tiles", "helijax_format", "helijax_layout")
_CHUNK_EDGE = 64
_CHUNK_MAX_BYTES = 1 << 20
# Cast to the variable's dtype: CF requires these attributes to match it.
_TYPED_ATTRS = ("flag_values", "flag_masks", "valid_min", "valid_max", "valid_range", "missing_value")


@dataclasses.dataclass(frozen=True, eq=False)
class Axis:
    """A swept coordinate; ``name`` is both the coordinate and the dimension name."""

    name: str
    values: np.ndarray
    units: str
    long_name: str

    def __post_init__(self) -> None:
        v = np.array(self.values, dtype=np.float64)
        if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)):
            raise StoreError(f"axis {self.name!r}: values must be a non-empty finite 1-D array")
        d = np.diff(v)
        if not (np.all(d > 0) or np.all(d < 0)):
            raise StoreError(f"axis {self.name!r}: values must be strictly monotonic")
        v.setflags(write=False)
        object.__setattr__(self, "values", v)


@dataclasses.dataclass(frozen=True, eq=False)
class Variable:
    """A data variable over ``(*axes, *extra_dims)``; ``fill`` marks points not yet computed.

    ``fill=None`` means NaN for floats and -1 for integers.
    """

    name: str
    dtype: str
    extra_dims: tuple[tuple[str, int], ...] = ()
    units: str = "1"
    long_name: str = ""
    attrs: dict = dataclasses.field(default_factory=dict)
    fill: float | int | None = None

    def __post_init__(self) -> None:
        dt = np.dtype(self.dtype)
        if dt.kind not in "iuf":
            raise StoreError(f"variable {self.name!r}: dtype {self.dtype} is not a plain integer or float type")
        fill = self.fill
        if fill is None:
            fill = np.nan if dt.kind == "f" else -1 if dt.kind == "i" else np.iinfo(dt).max
        if dt.kind != "f":
            if not float(fill).is_integer() or not np.can_cast(np.min_scalar_type(int(fill)), dt):
                raise StoreError(f"variable {self.name!r}: fill {fill!r} does not fit dtype {self.dtype}")
            fill = int(fill)
        object.__setattr__(self, "fill", dt.type(fill))
        object.__setattr__(self, "extra_dims", tuple((str(n), int(k)) for n, k in self.extra_dims))


class StoreError(Exception):
    """A user-facing, one-line problem with a sweep file."""


class ConfigMismatch(StoreError):
    """Resume refused: the file was written for another sweep configuration.

    ``differences`` lists ``(dotted_key, stored, new)`` as JSON text.
    """

    def __init__(self, message: str, differences: list[tuple[str, str, str]]):
        super().__init__(message)
        self.differences = differences


class StoreLocked(StoreError):
    """Another process is writing the file."""


def _canonical(config: dict) -> str:
    try:
        return json.dumps(config, sort_keys=True)
    except (TypeError, ValueError) as e:
        raise StoreError(f"config is not JSON-serialisable: {e}") from None


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, dict) and obj:
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: obj}


def _short(value: Any) -> str:
    """JSON of a config value, lists summarised so a message stays one readable line."""
    if isinstance(value, list) and len(value) > 4:
        return f"[{len(value)} values {json.dumps(value[0])} .. {json.dumps(value[-1])}]"
    return json.dumps(value, sort_keys=True)


def _config_differences(stored: dict, new: dict) -> list[tuple[str, str, str]]:
    a, b = _flatten(stored), _flatten(new)
    missing = "<missing>"
    diffs = []
    for key in sorted(set(a) | set(b)):
        sa = _short(a[key]) if key in a else missing
        sb = _short(b[key]) if key in b else missing
        if key not in a or key not in b or a[key] != b[key]:
            diffs.append((key, sa, sb))
    return diffs


def _attr(value: Any, dtype: np.dtype | None = None) -> Any:
    """Map a Python value to a plain HDF5 attribute (never an object array)."""
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, str) for v in value):
        return np.array(value, dtype=h5py.string_dtype())
    arr = np.asarray(value)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.int8)
    if arr.dtype.kind not in "iuf" or arr.ndim > 1 or arr.size == 0:
        raise StoreError(f"attribute value {value!r} is not a str, int, float or a list of them")
    return arr.astype(dtype) if dtype is not None else arr


def _is_lock_error(e: OSError) -> bool:
    msg = str(e).lower()
    return "unable to lock" in msg or "already open for write" in msg


def _chunks(shape: tuple[int, ...], n_grid: int, itemsize: int) -> tuple[int, ...]:
    c = [min(n, _CHUNK_EDGE) for n in shape[:n_grid]] + list(shape[n_grid:])
    while math.prod(c) * itemsize > _CHUNK_MAX_BYTES:
        grid = [i for i in range(n_grid) if c[i] > 1] or [i for i in range(len(c)) if c[i] > 1]
        i = max(grid, key=lambda i: c[i])
        c[i] = (c[i] + 1) // 2
    return tuple(c)


def _blocks(start: int, stop: int, shape: tuple[int, ...]) -> Iterator[tuple[tuple[slice, ...], int, int]]:
    """Split flat C-order ``[start, stop)`` into hyper-rectangles: ``(selection, a, b)``.

    At most ``2*ndim - 1`` blocks, so a tile costs a few hyperslab writes
    per variable instead of one per last-axis run.
    """
    if start >= stop:
        return
    inner = math.prod(shape[1:])
    full = tuple(slice(None) for _ in shape[1:])
    i0, r0 = divmod(start, inner)
    i1, r1 = divmod(stop, inner)
    if r0 == 0 and r1 == 0:
        yield (slice(i0, i1), *full), start, stop
        return

    def row(i: int, a: int, b: int) -> Iterator[tuple[tuple[slice, ...], int, int]]:
        for sel, x, y in _blocks(a, b, shape[1:]):
            yield (slice(i, i + 1), *sel), x + i * inner, y + i * inner

    if i0 == i1:
        yield from row(i0, r0, r1)
        return
    if r0:
        yield from row(i0, r0, inner)
        i0 += 1
    if i1 > i0:
        yield (slice(i0, i1), *full), i0 * inner, i1 * inner
    if r1:
        yield from row(i1, 0, r1)


class _Lock:
    """A sidecar ``<path>.lock`` naming the writer (pid, host).

    Explicit because HDF5's flock is unsupported on some filesystems and its
    error does not say who holds the file; a lock left by a dead process on
    this host is taken over.
    """

    def __init__(self, path: str):
        self.path = path + ".lock"
        self.content = f"{os.getpid()} {socket.gethostname()}\n"
        self.held = False

    def acquire(self, target: str) -> None:
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if self._stale(target):
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(self.path)
                continue
            except OSError as e:
                raise StoreError(f"cannot create {target}: {e.strerror} ({self.path})") from None
            with os.fdopen(fd, "w") as f:
                f.write(self.content)
            self.held = True
            return
        raise StoreLocked(f"{target} is locked ({self.path} keeps reappearing)")

    def _stale(self, target: str) -> bool:
        try:
            with open(self.path) as f:
                pid_s, host = f.read().split()
            pid = int(pid_s)
        except FileNotFoundError:
            return False  # released meanwhile: retry
        except (OSError, ValueError):
            raise StoreLocked(f"{target} has an unreadable lock {self.path}; "
                              "delete it if no other process is writing") from None
        if host != socket.gethostname():
            raise StoreLocked(f"{target} is being written by another process (pid {pid} on {host}); "
                              f"delete {self.path} if it is no longer running")
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            pass  # alive, another user's
        raise StoreLocked(f"{target} is being written by another process (pid {pid}); "
                          f"delete {self.path} if it is no longer running")

    def release(self) -> None:
        if self.held:
            self.held = False
            with contextlib.suppress(OSError), open(self.path) as f:
                if f.read() == self.content:  # never remove a lock taken over meanwhile
                    os.unlink(self.path)


class SweepStore:
    """A sweep file open for writing, tile by tile.

    Open with :meth:`create` or :meth:`resume`, never directly.
    """

    n_points: int
    n_tiles: int
    tile_size: int
    shape: tuple[int, ...]

    def __init__(self, path: str, f: h5py.File, lock: _Lock):
        self.path, self._f, self._lock = path, f, lock
        layout = json.loads(f.attrs["helijax_layout"])
        self._axes: list[str] = layout["axes"]
        self._vars: list[str] = layout["variables"]
        self.shape = tuple(int(f[a].shape[0]) for a in self._axes)
        self.n_points = math.prod(self.shape)
        self.tile_size = int(f.attrs["tile_size"])
        self.n_tiles = int(f.attrs["n_tiles"])
        self._extra = {v: f[v].shape[len(self.shape):] for v in self._vars}

    @staticmethod
    def _open(path: str, mode: str, lock: _Lock) -> h5py.File:
        try:
            # libver v108 (as netCDF-4): large attributes (config_text) without
            # the v110 superblock whose open-for-write flag outlives a crash.
            return h5py.File(path, mode, libver=("v108", "v108"), locking="best-effort",
                             rdcc_nbytes=16 << 20, rdcc_nslots=4099)
        except OSError as e:
            lock.release()
            if _is_lock_error(e):
                raise StoreLocked(f"{path} is being written by another process (HDF5 lock: {e})") from None
            raise StoreError(f"cannot open {path}: {e}") from None

    @classmethod
    def create(cls, path: str | os.PathLike, *, axes: Sequence[Axis], variables: Sequence[Variable],
               extra_coords: dict[str, tuple[Any, str, str]], tile_size: int, config: dict,
               config_text: str, attrs: dict) -> SweepStore:
        """Create a new sweep file; an existing one is the caller's to delete or resume."""
        path = os.fspath(path)
        config_json = _canonical(config)
        _validate(axes, variables, extra_coords, tile_size)
        parent = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(parent):
            raise StoreError(f"cannot create {path}: directory {parent} does not exist")
        lock = _Lock(path)
        lock.acquire(path)  # first, so a file in use reports its writer rather than "exists"
        if os.path.lexists(path):
            lock.release()
            raise StoreError(f"{path} already exists; delete it or resume it")
        f = cls._open(path, "w-", lock)
        try:
            _build(f, axes, variables, extra_coords, tile_size)
            f.attrs.update({"config_json": config_json, "config_text": config_text,
                            "config_hash": hashlib.sha256(config_json.encode()).hexdigest()})
            for k, v in attrs.items():
                if k in _RESERVED:
                    raise StoreError(f"attribute {k!r} is reserved")
                f.attrs[k] = _attr(v)
            f.flush()
        except BaseException:
            f.close()
            os.unlink(path)
            lock.release()
            raise
        return cls(path, f, lock)

    @classmethod
    def resume(cls, path: str | os.PathLike, *, config: dict) -> SweepStore:
        """Reopen a sweep file for writing if it was made for the same ``config``."""
        path = os.fspath(path)
        new_json = _canonical(config)
        if not os.path.isfile(path):
            raise StoreError(f"cannot resume {path}: no such file")
        lock = _Lock(path)
        lock.acquire(path)
        f = cls._open(path, "r+", lock)
        try:
            if f.attrs.get("helijax_format") != FORMAT:
                raise StoreError(f"{path} is not a helijax sweep file ({FORMAT})")
            stored_json = f.attrs["config_json"]
            if stored_json != new_json:
                diffs = _config_differences(json.loads(stored_json), json.loads(new_json))
                shown = "; ".join(f"{k} {a} != {b}" for k, a, b in diffs[:5])
                more = f"; and {len(diffs) - 5} more" if len(diffs) > 5 else ""
                raise ConfigMismatch(f"config differs: {shown}{more}", diffs)
            return cls(path, f, lock)
        except BaseException:
            f.close()
            lock.release()
            raise

    def tile_range(self, tile: int) -> tuple[int, int]:
        """Flat ``[start, stop)`` of a tile in C order over the axes."""
        if not 0 <= tile < self.n_tiles:
            raise IndexError(f"tile {tile} out of range [0, {self.n_tiles})")
        start = tile * self.tile_size
        return start, min(start + self.tile_size, self.n_points)

    def done(self) -> np.ndarray:
        return self._f["tile_done"][...] != 0

    def pending(self) -> list[int]:
        return [int(t) for t in np.flatnonzero(~self.done())]

    def write_tile(self, tile: int, data: dict[str, np.ndarray]) -> None:
        """Store one tile; it counts as done only once all its data are written and flushed.

        Write errors (a full disk) propagate; earlier tiles stay readable.
        """
        start, stop = self.tile_range(tile)
        if set(data) != set(self._vars):
            raise ValueError(f"tile data must have exactly the variables {sorted(self._vars)}, got {sorted(data)}")
        arrays = {}
        for name in self._vars:
            arr = np.asarray(data[name])
            want = (stop - start, *self._extra[name])
            if arr.shape != want:
                raise ValueError(f"tile {tile}: {name} has shape {arr.shape}, expected {want}")
            if not np.can_cast(arr.dtype, self._f[name].dtype, "same_kind"):
                raise ValueError(f"tile {tile}: {name} is {arr.dtype}, cannot store as {self._f[name].dtype}")
            arrays[name] = arr
        blocks = list(_blocks(start, stop, self.shape))
        for name, arr in arrays.items():
            ds = self._f[name]
            for sel, a, b in blocks:
                block = tuple(s.stop - s.start if s.start is not None else n for s, n in zip(sel, self.shape))
                ds[sel] = arr[a - start:b - start].reshape(block + self._extra[name])
        self._f["tile_done"][tile] = 1
        self._f.flush()

    def set_attrs(self, **attrs: Any) -> None:
        """Record provenance that changes during the run (end time, wall time)."""
        for k, v in attrs.items():
            if k in _RESERVED:
                raise StoreError(f"attribute {k!r} is reserved")
            self._f.attrs[k] = _attr(v)
        self._f.flush()

    def attr(self, name: str, default: Any = None) -> Any:
        """A root attribute, or ``default`` if absent."""
        return self._f.attrs.get(name, default)

    def close(self) -> None:
        if self._f.id.valid:
            self._f.close()
        self._lock.release()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _validate(axes: Sequence[Axis], variables: Sequence[Variable], extra_coords: dict, tile_size: int) -> None:
    if not axes or not variables:
        raise StoreError("a sweep needs at least one axis and one variable")
    if int(tile_size) < 1:
        raise StoreError(f"tile_size must be >= 1, got {tile_size}")
    names = [a.name for a in axes] + list(extra_coords) + [v.name for v in variables] + ["tile", "tile_done"]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise StoreError(f"names used twice among axes, extra dims and variables: {', '.join(dup)}")
    for v in variables:
        for dim, size in v.extra_dims:
            if dim not in extra_coords:
                raise StoreError(f"variable {v.name!r}: extra dim {dim!r} has no entry in extra_coords")
            if len(extra_coords[dim][0]) != size:
                raise StoreError(f"variable {v.name!r}: dim {dim!r} has size {size} but "
                                 f"{len(extra_coords[dim][0])} coordinate values")


def _coord(f: h5py.File, name: str, values: Any, units: str, long_name: str) -> h5py.Dataset:
    vals = list(values) if not isinstance(values, np.ndarray) else values
    if len(vals) and all(isinstance(v, str) for v in vals):
        ds = f.create_dataset(name, data=np.array(vals, dtype=h5py.string_dtype()))
    else:
        arr = np.asarray(vals)
        if arr.dtype.kind not in "iuf" or arr.ndim != 1:
            raise StoreError(f"coordinate {name!r}: values must be 1-D numbers or strings")
        ds = f.create_dataset(name, data=arr)
    ds.make_scale(name)
    ds.attrs.update(units=units, long_name=long_name)
    return ds


def _build(f: h5py.File, axes: Sequence[Axis], variables: Sequence[Variable],
           extra_coords: dict, tile_size: int) -> None:
    shape = tuple(len(a.values) for a in axes)
    n_tiles = -(-math.prod(shape) // int(tile_size))
    scales = {a.name: _coord(f, a.name, a.values, a.units, a.long_name) for a in axes}
    for dim, (values, units, long_name) in extra_coords.items():
        scales[dim] = _coord(f, dim, values, units, long_name)
    scales["tile"] = _coord(f, "tile", np.arange(n_tiles, dtype=np.int64), "1", "tile index")
    done = f.create_dataset("tile_done", shape=(n_tiles,), dtype=np.uint8, fillvalue=0)
    done.attrs.update(units="1", long_name="tile written and flushed",
                      flag_values=np.array([0, 1], np.uint8), flag_meanings="pending done")
    done.dims[0].attach_scale(scales["tile"])
    for v in variables:
        dt = np.dtype(v.dtype)
        vshape = shape + tuple(k for _, k in v.extra_dims)
        ds = f.create_dataset(v.name, shape=vshape, dtype=dt, fillvalue=v.fill,
                              chunks=_chunks(vshape, len(shape), dt.itemsize),
                              compression="gzip", compression_opts=4, shuffle=True)
        ds.attrs["_FillValue"] = np.array(v.fill, dtype=dt)
        ds.attrs.update(units=v.units, long_name=v.long_name or v.name)
        for k, val in v.attrs.items():
            ds.attrs[k] = _attr(val, dt if k in _TYPED_ATTRS else None)
        for i, dim in enumerate([a.name for a in axes] + [d for d, _ in v.extra_dims]):
            ds.dims[i].attach_scale(scales[dim])
    f.attrs.update(helijax_format=FORMAT, tile_size=np.int64(tile_size), n_tiles=np.int64(n_tiles),
                   helijax_layout=json.dumps({"axes": [a.name for a in axes],
                                              "variables": [v.name for v in variables]}))


def load(path: str | os.PathLike) -> Any:
    """Read a sweep file or a runs file into memory as an ``xarray.Dataset`` and close it.

    Floats not yet computed read as their fill (NaN). Integer variables keep
    their dtype and fill value (e.g. int8 ``regime`` = -1 where not computed),
    with ``_FillValue`` moved to ``.encoding``; plain
    ``xarray.open_dataset(path, engine="h5netcdf")`` instead masks them to
    floats with NaN, as CF decoding does for any integer with ``_FillValue``.
    """
    try:
        import h5netcdf  # noqa: F401
        import xarray as xr
    except ImportError as e:
        raise StoreError(f"loading a sweep needs xarray and h5netcdf ({e.name} is missing): "
                         "pip install xarray h5netcdf") from None
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise StoreError(f"cannot load {path}: no such file")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("helijax_format") not in (FORMAT, RUNS_FORMAT):
                raise StoreError(f"{path} is not a helijax sweep file ({FORMAT}) or runs file ({RUNS_FORMAT})")
            ints = [v for v in json.loads(f.attrs["helijax_layout"])["variables"] if f[v].dtype.kind in "iu"]
        with xr.open_dataset(path, engine="h5netcdf", mask_and_scale={v: False for v in ints},
                             decode_times=False, decode_timedelta=False) as ds:
            ds.load()
    except OSError as e:
        if _is_lock_error(e):
            raise StoreLocked(f"{path} is being written by another process; wait for it or set "
                              "HDF5_USE_FILE_LOCKING=FALSE to read a snapshot at your own risk") from None
        raise StoreError(f"cannot load {path}: {e}") from None
    for v in ints:
        if "_FillValue" in ds[v].attrs:
            ds[v].encoding["_FillValue"] = ds[v].attrs.pop("_FillValue")
    return ds


# --- runs files: a few trajectories, written whole ----------------------------------

RUNS_FORMAT = "helijax-runs-1"
_RUNS_NAMES = ("run", "time", "component", "exponent", "trajectory", "lyapunov", "lyapunov_stderr")


def _runs_chunks(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...]:
    """Chunks of one run's contiguous stretch of time (all components): <= 1 MiB."""
    if len(shape) < 3:
        return tuple(max(1, n) for n in shape)
    per_row = itemsize * shape[2]
    return (1, max(1, min(shape[1], _CHUNK_MAX_BYTES // per_row)), shape[2])


def _time_coord(f: h5py.File, t: np.ndarray) -> h5py.Dataset:
    """The ``time`` scale, compressed like the data: it is as long as the trajectories."""
    ds = f.create_dataset("time", data=t, chunks=(max(1, min(t.size, _CHUNK_MAX_BYTES // 8)),),
                          compression="gzip", compression_opts=4, shuffle=True)
    ds.make_scale("time")
    ds.attrs.update(units="s", long_name="time")
    return ds


def _unique_strings(kind: str, values: Sequence[str]) -> list[str]:
    if isinstance(values, str):
        raise StoreError(f"{kind} must be a sequence of strings, not one string {values!r}")
    out = list(values)
    if not out or not all(isinstance(v, str) and v for v in out):
        raise StoreError(f"{kind} must be a non-empty sequence of non-empty strings, got {out!r}")
    dup = sorted({v for v in out if out.count(v) > 1})
    if dup:
        raise StoreError(f"{kind} used twice: {', '.join(dup)}")
    return out


def _numeric(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.int8)
    if arr.dtype.kind not in "iuf":
        raise StoreError(f"{name}: values must be numbers, got dtype {arr.dtype}")
    if arr.shape != shape:
        raise StoreError(f"{name}: shape {arr.shape}, expected {shape}")
    return arr


def write_runs(path: str | os.PathLike, *, runs: Sequence[str], time: np.ndarray, components: Sequence[str],
               units: Mapping[str, str], data: np.ndarray, lyapunov: np.ndarray | None = None,
               lyapunov_stderr: np.ndarray | None = None,
               run_vars: Mapping[str, tuple[np.ndarray, str, str]] | None = None,
               config: dict, config_text: str, attrs: Mapping[str, Any]) -> None:
    """Write a "runs" file: named trajectories on a common time grid, complete or absent.

    ``data`` is ``(n_runs, n_time, n_components)``; NaN marks samples a run
    does not have (e.g. after it diverged). ``units`` maps every component to
    its unit. ``lyapunov``/``lyapunov_stderr`` are ``(n_runs, k)``;
    ``run_vars`` maps a name to ``((n_runs,) numbers, units, long_name)``.

    Layout: dimension scales ``run`` and ``component`` (strings), ``time``
    (float64, s) and, with exponents, ``exponent`` (1..k); ``trajectory`` is
    ``(run, time, component)`` with ``component_units``, the ``;``-joined unit
    of each component (also on the ``component`` coordinate), and ``units``,
    the common unit or ``"mixed: see component_units"``. Root attributes:
    ``helijax_format`` = :data:`RUNS_FORMAT`, ``config_json`` (canonical),
    ``config_hash`` (its sha256), ``config_text`` and ``attrs``.

    The file is built as ``<path>.tmp`` in the same directory, flushed, synced
    and renamed over ``path``: an existing file is replaced, and a failure
    leaves ``path`` untouched (and no ``.tmp``).
    """
    path = os.fspath(path)
    config_json = _canonical(config)
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise StoreError(f"cannot create {path}: directory {parent} does not exist")
    runs = _unique_strings("run names", runs)
    components = _unique_strings("components", components)
    t = np.asarray(time)
    if t.dtype.kind not in "iuf" or t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise StoreError("time must be a non-empty finite 1-D array of numbers")
    t = t.astype(np.float64)
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise StoreError("time must be strictly increasing")
    units = dict(units)
    if set(units) != set(components):
        missing, extra = sorted(set(components) - set(units)), sorted(set(units) - set(components))
        raise StoreError(f"units must name exactly the components (missing {missing}, extra {extra})")
    unit_list = [units[c] for c in components]
    if not all(isinstance(u, str) and u and ";" not in u for u in unit_list):
        raise StoreError(f"units must be non-empty strings without ';', got {unit_list!r}")
    n_runs, n_time, n_comp = len(runs), t.size, len(components)
    traj = _numeric("data", data, (n_runs, n_time, n_comp)).astype(np.float64)
    exps: dict[str, np.ndarray] = {}
    if lyapunov_stderr is not None and lyapunov is None:
        raise StoreError("lyapunov_stderr given without lyapunov")
    if lyapunov is not None:
        lam = np.asarray(lyapunov)
        if lam.ndim != 2 or lam.shape[0] != n_runs or lam.shape[1] < 1:
            raise StoreError(f"lyapunov: shape {lam.shape}, expected ({n_runs}, k) with k >= 1")
        exps["lyapunov"] = _numeric("lyapunov", lam, lam.shape).astype(np.float64)
        if lyapunov_stderr is not None:
            exps["lyapunov_stderr"] = _numeric("lyapunov_stderr", lyapunov_stderr, lam.shape).astype(np.float64)
    extra: dict[str, tuple[np.ndarray, str, str]] = {}
    for name, spec in dict(run_vars or {}).items():
        if not isinstance(name, str) or not name or "/" in name or name in _RUNS_NAMES:
            raise StoreError(f"run variable name {name!r} is empty, contains '/' or is reserved")
        try:
            values, vunits, long_name = spec
        except (TypeError, ValueError):
            raise StoreError(f"run variable {name!r}: expected (values, units, long_name)") from None
        if not (isinstance(vunits, str) and isinstance(long_name, str)):
            raise StoreError(f"run variable {name!r}: units and long_name must be strings")
        extra[name] = (_numeric(f"run variable {name!r}", values, (n_runs,)), vunits, long_name)
    for k in attrs:
        if k in _RESERVED:
            raise StoreError(f"attribute {k!r} is reserved")
    root_attrs = {k: _attr(v) for k, v in attrs.items()}

    tmp = path + ".tmp"
    f = None
    try:
        try:
            f = h5py.File(tmp, "w", libver=("v108", "v108"), locking="best-effort")
        except OSError as e:
            if _is_lock_error(e):
                raise StoreLocked(f"{tmp} is being written by another process (HDF5 lock: {e})") from None
            raise StoreError(f"cannot create {path}: {e}") from None
        joined = ";".join(unit_list)
        scales = {"run": _coord(f, "run", runs, "1", "run name"),
                  "time": _time_coord(f, t),
                  "component": _coord(f, "component", components, "1", "trajectory component")}
        scales["component"].attrs["component_units"] = joined
        if exps:
            k = next(iter(exps.values())).shape[1]
            scales["exponent"] = _coord(f, "exponent", np.arange(1, k + 1, dtype=np.int64), "1",
                                        "exponent index (1 = largest)")

        def var(name: str, arr: np.ndarray, dims: tuple[str, ...], units_: str, long_name: str) -> h5py.Dataset:
            kw: dict[str, Any] = {}
            if arr.dtype.kind == "f":
                kw["fillvalue"] = np.nan
            ds = f.create_dataset(name, data=arr, chunks=_runs_chunks(arr.shape, arr.dtype.itemsize),
                                  compression="gzip", compression_opts=4, shuffle=True, **kw)
            if arr.dtype.kind == "f":
                ds.attrs["_FillValue"] = np.array(np.nan, dtype=arr.dtype)
            ds.attrs.update(units=units_, long_name=long_name)
            for i, dim in enumerate(dims):
                ds.dims[i].attach_scale(scales[dim])
            return ds

        uniform = unit_list[0] if len(set(unit_list)) == 1 else "mixed: see component_units"
        var("trajectory", traj, ("run", "time", "component"), uniform, "trajectory of each run")
        f["trajectory"].attrs["component_units"] = joined
        if "lyapunov" in exps:
            var("lyapunov", exps["lyapunov"], ("run", "exponent"), "1/s", "Lyapunov exponents, descending")
        if "lyapunov_stderr" in exps:
            var("lyapunov_stderr", exps["lyapunov_stderr"], ("run", "exponent"), "1/s",
                "standard error of the Lyapunov exponents")
        for name, (values, vunits, long_name) in extra.items():
            var(name, values, ("run",), vunits, long_name or name)
        f.attrs.update({"helijax_format": RUNS_FORMAT, "config_json": config_json, "config_text": config_text,
                        "config_hash": hashlib.sha256(config_json.encode()).hexdigest(),
                        "helijax_layout": json.dumps({"dims": list(scales),
                                                      "variables": ["trajectory", *exps, *extra]})})
        f.attrs.update(root_attrs)
        f.flush()
        f.close()
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        if f is not None:  # else the .tmp is not ours (e.g. another writer holds it)
            if f.id.valid:
                f.close()
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # make the rename itself durable
        dfd = os.open(parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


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
