"""The HDF5 layer of a sweep: one self-describing, resumable, crash-safe file per sweep.

Deliberately free of JAX: it stores NumPy arrays, so results stay readable
(``h5py``, ``xarray``/``h5netcdf``, netCDF tools) without the engine.

Layout: every swept axis and every extra dimension is a 1-D coordinate
dataset made an HDF5 dimension scale and attached to the data variables, so
``xarray.open_dataset(path, engine="h5netcdf")`` sees named dimensions. A
``tile_done`` mask over the ``tile`` dimension records which tiles are written.

Crash safety: HDF5 has no journal, and a write interrupted inside a chunk or
its B-tree can make the whole file unreadable. So while a sweep runs, the
truth is the journal ``<path>.journal/``: ``skeleton.h5`` (the file as created,
never modified), one checksummed record per finished tile (written to a
temporary, fsync'd, renamed, the directory fsync'd) and ``attrs.json``. The
HDF5 file is updated in place from the journal every few seconds under a
durable ``dirty`` marker; recovery (on resume or load) rebuilds it from the
journal into a temporary and renames it if the marker shows an update was
interrupted. The journal is dropped once the file is complete and synced.
Readers of a running sweep read the skeleton and the records, never the
file being updated. SWMR is not used: a crashed SWMR writer leaves flags that
block reopening, and it does not protect compressed chunks against a torn write.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import json
import math
import os
import shutil
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import h5py
import numpy as np

from ._errors import HelijaxError

FORMAT = "helijax-sweep-1"
_RESERVED = ("config_json", "config_hash", "config_text", "tile_size", "n_tiles", "helijax_format", "helijax_layout",
             "helijax_derived")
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
        raw = np.asarray(self.values)
        # Integer coordinates (e.g. ``member`` 0..M-1) stay integers; anything else is float64.
        v = np.array(raw, dtype=np.int64 if raw.dtype.kind in "iu" else np.float64)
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


class StoreError(HelijaxError):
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
    return "unable to lock" in msg or "already open for" in msg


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


# --- the journal: finished tiles, each written whole or not at all ---------------

#: Seconds between in-place updates of the HDF5 file from the journal (and at close); env HELIJAX_APPLY_INTERVAL.
APPLY_INTERVAL = float(os.environ.get("HELIJAX_APPLY_INTERVAL", "2.0"))
_REC_MAGIC = b"HJTILE1\n"
_SKELETON = "skeleton.h5"
_DIRTY = "dirty"
#: The journal record of the datasets computed from the whole sweep at its end (fractions, attractors).
_DERIVED = "derived.rec"
_DERIVED_MAGIC = b"HJDERIV1\n"
#: Marker: the sweep is finished only once its derived record exists (the journal is kept until then).
_DERIVED_REQUIRED = "derived.required"


def journal_path(path: str | os.PathLike) -> str:
    """The journal directory of a sweep file: ``<path>.journal``."""
    return os.fspath(path) + ".journal"


def exists(path: str | os.PathLike) -> bool:
    """Whether a sweep file or its journal (an interrupted sweep) is at ``path``."""
    return os.path.lexists(path) or os.path.isdir(journal_path(path))


def _notice(message: str) -> None:
    print(f"helijax: {message}", file=sys.stderr, flush=True)


def _write_all(fd: int, data: bytes | memoryview) -> None:
    """``os.write`` until done: the one place the journal's bytes go out (tests inject faults here)."""
    view = memoryview(data).cast("B")
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _fsync_dir(d: str) -> None:
    with contextlib.suppress(OSError):  # some filesystems cannot sync a directory
        fd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_file(p: str) -> None:
    fd = os.open(p, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_atomic(path: str, parts: Sequence[bytes | memoryview]) -> None:
    """Write ``path`` whole or not at all: ``.tmp``, fsync, rename, fsync the directory."""
    tmp = path + ".tmp"
    fd = os.open(tmp, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o644)
    try:
        for p in parts:
            _write_all(fd, p)
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    os.close(fd)
    os.replace(tmp, path)
    _fsync_dir(os.path.dirname(path))


def _copy_durable(src: str, dst: str) -> None:
    tmp = dst + ".tmp"
    try:
        shutil.copyfile(src, tmp)
        _fsync_file(tmp)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    os.replace(tmp, dst)
    _fsync_dir(os.path.dirname(os.path.abspath(dst)))


def _record_name(tile: int) -> str:
    return f"tile-{tile:09d}.rec"


def _frame(magic: bytes, header: dict, arrays: Sequence[np.ndarray]) -> list[bytes | memoryview]:
    """A journal record: magic, header length, JSON header, raw C-order arrays, sha256 of all before."""
    head = json.dumps(header).encode()
    parts: list[bytes | memoryview] = [magic, struct.pack("<Q", len(head)), head]
    parts += [memoryview(a).cast("B") if a.size else b"" for a in arrays]
    h = hashlib.sha256()
    for p in parts:
        h.update(p)
    return [*parts, h.digest()]


def _unframe(raw: bytes, magic: bytes, arrays: Callable[[dict], Sequence[tuple[str, list[int]]]]
             ) -> tuple[dict, list[np.ndarray]] | None:
    """The header and arrays of a :func:`_frame` record, or None if it is damaged (bad checksum,
    truncated); ``arrays(header)`` lists the (dtype, shape) of the arrays in order."""
    if len(raw) < len(magic) + 8 + 32 or not raw.startswith(magic):
        return None
    if hashlib.sha256(memoryview(raw)[:-32]).digest() != raw[-32:]:
        return None
    (n,) = struct.unpack_from("<Q", raw, len(magic))
    pos = len(magic) + 8
    try:
        header = json.loads(raw[pos:pos + n])
        pos += n
        out = []
        for dt, shape in arrays(header):
            dtype, count = np.dtype(dt), math.prod(shape)
            out.append(np.frombuffer(raw, dtype, count, pos).reshape(shape))
            pos += count * dtype.itemsize
        return header, out
    except (ValueError, KeyError, TypeError):
        return None


def _encode_tile(tile: int, arrays: Mapping[str, np.ndarray]) -> list[bytes | memoryview]:
    """A tile record (:func:`_frame`): the header names each variable's dtype and shape."""
    return _frame(_REC_MAGIC, {"tile": tile, "vars": [[n, a.dtype.str, list(a.shape)] for n, a in arrays.items()]},
                  list(arrays.values()))


def _decode_tile(raw: bytes) -> tuple[int, dict[str, np.ndarray]] | None:
    """The tile and arrays of a record, or None if it is damaged (bad checksum, truncated)."""
    got = _unframe(raw, _REC_MAGIC, lambda h: [(dt, shape) for _, dt, shape in h["vars"]])
    if got is None:
        return None
    header, arrays = got
    try:
        return int(header["tile"]), {v[0]: a for v, a in zip(header["vars"], arrays)}
    except (ValueError, KeyError, TypeError):
        return None


def _read_record(p: str) -> tuple[int, dict[str, np.ndarray]] | None:
    with open(p, "rb") as f:
        return _decode_tile(f.read())


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


@dataclasses.dataclass
class Derived:
    """Datasets computed from the whole sweep once its tiles are done: name -> (dims, array, attrs),
    plus the new dimensions they use, dim -> (values, units, long_name)."""

    datasets: dict[str, tuple[tuple[str, ...], np.ndarray, dict]]
    coords: dict[str, tuple[Any, str, str]]

    def encode(self) -> list[bytes | memoryview]:
        arrays = {n: np.array(a, order="C") for n, (_, a, _) in self.datasets.items()}  # 0-d stays 0-d
        header = {
            "datasets": [[n, list(d), arrays[n].dtype.str, list(arrays[n].shape), _jsonable(at)]
                         for n, (d, _, at) in self.datasets.items()],
            "coords": {k: [_jsonable(list(v) if not isinstance(v, np.ndarray) else v), u, ln]
                       for k, (v, u, ln) in self.coords.items()}}
        return _frame(_DERIVED_MAGIC, header, list(arrays.values()))

    @classmethod
    def read(cls, path: str) -> tuple[Derived, str] | None:
        """The record and its checksum (hex), or None where it is missing or damaged."""
        try:
            with open(path, "rb") as f:
                raw = f.read()
        except FileNotFoundError:
            return None
        got = _unframe(raw, _DERIVED_MAGIC, lambda h: [(d[2], d[3]) for d in h["datasets"]])
        if got is None:
            return None
        header, arrays = got
        try:
            datasets = {name: (tuple(dims), a.copy(), attrs)
                        for (name, dims, _, _, attrs), a in zip(header["datasets"], arrays)}
            coords = {k: (v, u, ln) for k, (v, u, ln) in header["coords"].items()}
        except (ValueError, KeyError, TypeError):
            return None
        return cls(datasets, coords), raw[-32:].hex()


def _write_derived(f: h5py.File, derived: Derived, digest: str) -> None:
    """Replace the file's derived datasets (and the dimensions only they use) by ``derived``."""
    old = json.loads(f.attrs.get("helijax_derived", "{}") or "{}")
    for name in old.get("variables", []):
        if name in f:
            ds = f[name]
            for i, dim in enumerate(old.get("dims", {}).get(name, [])):
                if dim in f:
                    with contextlib.suppress(Exception):
                        ds.dims[i].detach_scale(f[dim])
            del f[name]
    for name in old.get("coords", []):
        if name in f:
            del f[name]
    made = []
    for dim, (values, units, long_name) in derived.coords.items():
        if dim not in f:
            _coord(f, dim, values, units, long_name)
            made.append(dim)
    for name, (dims, arr, attrs) in derived.datasets.items():
        if name in f:
            raise StoreError(f"derived dataset {name!r} would replace a dataset of the sweep")
        kw: dict[str, Any] = {}
        fill = np.nan if arr.dtype.kind == "f" else -1 if arr.dtype.kind == "i" else None
        if arr.ndim and arr.size:
            kw = dict(chunks=_chunks(arr.shape, arr.ndim, arr.dtype.itemsize), compression="gzip",
                      compression_opts=4, shuffle=True)
        if fill is not None:
            kw["fillvalue"] = fill
        ds = f.create_dataset(name, data=arr, **kw)
        if fill is not None:
            ds.attrs["_FillValue"] = np.array(fill, dtype=arr.dtype)
        for k, val in attrs.items():
            ds.attrs[k] = _attr(val, arr.dtype if k in _TYPED_ATTRS else None)
        for i, dim in enumerate(dims):
            if dim not in f:
                raise StoreError(f"derived dataset {name!r}: dimension {dim!r} has no coordinate")
            ds.dims[i].attach_scale(f[dim])
    f.attrs["helijax_derived"] = json.dumps({"variables": list(derived.datasets), "coords": made,
                                             "dims": {n: list(d) for n, (d, _, _) in derived.datasets.items()},
                                             "sha256": digest})


def _h5open(path: str, mode: str) -> h5py.File:
    """Open the HDF5 file (tests inject faults here).

    libver v108 (as netCDF-4): large attributes (config_text) without the
    v110 superblock whose open-for-write flag outlives a crash.
    """
    return h5py.File(path, mode, libver=("v108", "v108"), locking="best-effort",
                     rdcc_nbytes=16 << 20, rdcc_nslots=4099)


def _is_disk_full(e: BaseException) -> bool:
    return getattr(e, "errno", None) == errno.ENOSPC or "no space left" in str(e).lower() or "errno = 28" in str(e)


@dataclasses.dataclass
class _Journal:
    """What a journal holds: the skeleton's layout and attributes, the finished tiles, the run's attributes."""

    path: str  # the sweep file
    axes: list[str]
    variables: dict[str, tuple[np.dtype, tuple[int, ...]]]  # name -> (dtype, extra dims)
    shape: tuple[int, ...]
    tile_size: int
    n_tiles: int
    root_attrs: dict[str, Any]
    skeleton_done: np.ndarray
    records: dict[int, str]  # tile -> record file
    run_attrs: dict[str, Any]
    damaged: int = 0

    @property
    def dir(self) -> str:
        return journal_path(self.path)

    @property
    def done(self) -> np.ndarray:
        d = self.skeleton_done.copy()
        d[list(self.records)] = True
        return d

    @classmethod
    def read(cls, path: str, *, discard_damaged: bool, verify: bool = True) -> _Journal:
        j = journal_path(path)
        skel = os.path.join(j, _SKELETON)
        if not os.path.isfile(skel):
            raise StoreError(f"{j} has no {_SKELETON}: not a helijax journal; delete it if {path} is complete")
        try:
            with h5py.File(skel, "r") as f:
                if f.attrs.get("helijax_format") != FORMAT:
                    raise StoreError(f"{path} is not a helijax sweep file ({FORMAT})")
                layout = json.loads(f.attrs["helijax_layout"])
                shape = tuple(int(f[a].shape[0]) for a in layout["axes"])
                variables = {v: (f[v].dtype, tuple(f[v].shape[len(shape):])) for v in layout["variables"]}
                root = {k: f.attrs[k] for k in f.attrs}
                skel_done = f["tile_done"][...] != 0
        except OSError as e:
            raise StoreError(f"cannot read the journal of {path}: {skel}: {e}") from None
        records, damaged = {}, 0
        for entry in os.scandir(j):
            name = entry.name
            if name.startswith("tile-") and name.endswith(".rec"):
                tile = int(name[5:-4])
                if not verify:  # listed only: readers check each record as they decode it
                    records[tile] = entry.path
                    continue
                got = _read_record(entry.path)
                ok = got is not None and got[0] == tile and set(got[1]) == set(variables) and all(
                    got[1][v].dtype == variables[v][0] for v in variables)
                if ok:
                    records[tile] = entry.path
                else:
                    damaged += 1
                    if discard_damaged:
                        os.unlink(entry.path)
        run_attrs: dict[str, Any] = {}
        with contextlib.suppress(FileNotFoundError, ValueError):
            with open(os.path.join(j, "attrs.json"), encoding="utf-8") as f:
                run_attrs = json.load(f)
        return cls(path, layout["axes"], variables, shape, int(root["tile_size"]), int(root["n_tiles"]), root,
                   skel_done, records, run_attrs, damaged)

    def tile_range(self, tile: int) -> tuple[int, int]:
        start = tile * self.tile_size
        return start, min(start + self.tile_size, math.prod(self.shape))

    def write_tiles(self, f: h5py.File, tiles: Mapping[int, Mapping[str, np.ndarray] | None]) -> None:
        """Write tiles (arrays, or None: read from the record) into an open HDF5 file, then their mask."""
        for tile, arrays in sorted(tiles.items()):
            if arrays is None:
                got = _read_record(self.records[tile])
                if got is None:
                    raise StoreError(f"journal record {self.records[tile]} was damaged after it was checked")
                arrays = got[1]
            start, stop = self.tile_range(tile)
            blocks = list(_blocks(start, stop, self.shape))
            for name, arr in arrays.items():
                ds, extra = f[name], self.variables[name][1]
                for sel, a, b in blocks:
                    block = tuple(s.stop - s.start if s.start is not None else n for s, n in zip(sel, self.shape))
                    ds[sel] = arr[a - start:b - start].reshape(block + extra)
        if tiles:
            mask = f["tile_done"][...]
            mask[sorted(tiles)] = 1
            f["tile_done"][...] = mask

    def apply(self, tiles: Mapping[int, Mapping[str, np.ndarray] | None], attrs: Mapping[str, Any]) -> bool:
        """Update the HDF5 file in place; False if a reader holds it open (nothing written)."""
        def write(f):
            self.write_tiles(f, tiles)
            for k, v in attrs.items():
                f.attrs[k] = _attr(v)

        return self._update_in_place(write)

    def _update_in_place(self, write) -> bool:
        """Run ``write(f)`` on the HDF5 file opened in place; False if a reader holds it (nothing written).

        The ``dirty`` marker is made durable before the file is touched and
        removed once it is synced: a crash in between leaves the marker, and
        recovery rebuilds the file from the skeleton and the records.
        """
        marker = os.path.join(self.dir, _DIRTY)
        fd = os.open(marker, os.O_CREAT | os.O_WRONLY, 0o644)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        _fsync_dir(self.dir)
        try:
            f = _h5open(self.path, "r+")
        except OSError as e:
            if _is_lock_error(e):
                os.unlink(marker)  # nothing was written
                return False
            raise
        try:
            write(f)
        finally:
            f.close()
        _fsync_file(self.path)
        os.unlink(marker)  # not synced: a marker that reappears after a power cut only costs a rebuild
        return True

    def derived(self) -> tuple[Derived, str] | None:
        return Derived.read(os.path.join(self.dir, _DERIVED))

    def finished(self) -> bool:
        """Every tile done, and the derived record written where the sweep asked for one."""
        return bool(self.done.all()) and not (os.path.exists(os.path.join(self.dir, _DERIVED_REQUIRED))
                                              and self.derived() is None)

    def apply_derived(self) -> bool:
        """Write the journal's derived datasets into the file in place (as :meth:`apply`)."""
        got = self.derived()
        if got is None:
            return True
        return self._update_in_place(lambda f: _write_derived(f, *got))

    def derived_applied(self) -> bool:
        """Whether the file holds the journal's derived record (or there is none)."""
        got = self.derived()
        if got is None:
            return True
        try:
            with h5py.File(self.path, "r") as f:
                return json.loads(f.attrs.get("helijax_derived", "{}") or "{}").get("sha256") == got[1]
        except (OSError, ValueError):
            return False

    def rebuild(self) -> None:
        """Build the HDF5 file afresh from the skeleton and every record: ``.tmp``, fsync, rename."""
        tmp = self.path + ".tmp"
        try:
            shutil.copyfile(os.path.join(self.dir, _SKELETON), tmp)
            f = _h5open(tmp, "r+")
            try:
                self.write_tiles(f, dict.fromkeys(self.records))
                mask = f["tile_done"][...]
                mask[self.done] = 1
                f["tile_done"][...] = mask
                for k, v in self.run_attrs.items():
                    f.attrs[k] = _attr(v)
                got = self.derived()
                if got is not None:
                    _write_derived(f, *got)
            finally:
                f.close()
            _fsync_file(tmp)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        os.replace(tmp, self.path)
        _fsync_dir(os.path.dirname(os.path.abspath(self.path)))
        with contextlib.suppress(FileNotFoundError):
            os.unlink(os.path.join(self.dir, _DIRTY))

    def drop(self) -> None:
        """Remove the journal of a complete, synced file: renamed away first, so it vanishes at once."""
        gone = self.dir + ".drop"
        os.rename(self.dir, gone)
        _fsync_dir(os.path.dirname(os.path.abspath(self.path)))
        shutil.rmtree(gone, ignore_errors=True)


def _clean_leftovers(path: str) -> None:
    """Remove what an interrupted create, rebuild, record write or journal drop left behind."""
    j = journal_path(path)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path + ".tmp")
    for d in (j + ".tmp", j + ".drop"):
        if os.path.isdir(d):
            shutil.rmtree(d, ignore_errors=True)
    if os.path.isdir(j):
        for entry in os.scandir(j):
            if entry.name.endswith(".tmp"):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(entry.path)


def _file_state(path: str) -> tuple[np.ndarray | None, str]:
    """The HDF5 file's done mask, or None and why it cannot be trusted."""
    if not os.path.isfile(path):
        return None, "the file was missing"
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("helijax_format") != FORMAT:
                return None, "the file was not a sweep file"
            return f["tile_done"][...] != 0, ""
    except (OSError, KeyError) as e:
        return None, f"the file was unreadable ({str(e).splitlines()[0][:80]})"


def _recover(path: str) -> _Journal:
    """Bring a sweep file up to date with its journal (the writer's lock held); returns the journal.

    A file without a journal (complete, or written before journals) gets one
    whose skeleton is a copy of the file. Prints one line if anything was
    recovered.
    """
    j = journal_path(path)
    _clean_leftovers(path)
    if not os.path.isdir(j):
        if not os.path.isfile(path):
            raise StoreError(f"cannot resume {path}: no such file")
        done, why = _file_state(path)
        if done is None:
            if why == "the file was not a sweep file":
                raise StoreError(f"{path} is not a helijax sweep file ({FORMAT})")
            raise StoreError(f"cannot open {path}: {why[len('the file was '):]} and it has no journal {j}")
        os.mkdir(j + ".tmp")
        _copy_durable(path, os.path.join(j + ".tmp", _SKELETON))
        os.rename(j + ".tmp", j)
        _fsync_dir(os.path.dirname(os.path.abspath(path)))
    jr = _Journal.read(path, discard_damaged=True)
    done = jr.done
    file_done, why = _file_state(path)
    if os.path.exists(os.path.join(j, _DIRTY)):
        file_done, why = None, "an update of the file was interrupted"
    elif file_done is not None and (file_done.shape != done.shape or np.any(file_done & ~done)):
        file_done, why = None, "the file held tiles its journal lacks"
    lost = f"; {jr.damaged} damaged journal record(s) dropped, to be recomputed" if jr.damaged else ""
    if file_done is None:
        jr.rebuild()
        _notice(f"recovered {path}: rebuilt from its journal ({int(done.sum())} finished tiles kept; {why}){lost}")
    else:
        todo = np.flatnonzero(done & ~file_done)
        if todo.size or jr.run_attrs:
            if not jr.apply(dict.fromkeys(todo.tolist()), jr.run_attrs):
                raise StoreLocked(f"{path} is open in a reader; close it and retry")
        if todo.size or lost:
            _notice(f"recovered {path}: merged {todo.size} finished tiles from its journal{lost}")
        if not jr.derived_applied() and not jr.apply_derived():
            raise StoreLocked(f"{path} is open in a reader; close it and retry")
    return jr


class SweepStore:
    """A sweep file open for writing, tile by tile, crash-safe at every instant.

    Open with :meth:`create` or :meth:`resume`, never directly. Each finished
    tile goes first to the journal ``<path>.journal/`` (one record per tile,
    checksummed, written to a temporary, fsync'd and renamed) and then, at
    most every :data:`APPLY_INTERVAL` seconds and at close, into the HDF5
    file in place. The journal is dropped once the file is complete and synced.
    """

    n_points: int
    n_tiles: int
    tile_size: int
    shape: tuple[int, ...]
    #: Seconds between in-place HDF5 updates (0: after every tile).
    apply_interval: float = APPLY_INTERVAL

    def __init__(self, path: str, journal: _Journal, lock: _Lock):
        self.path, self._j, self._lock = path, journal, lock
        self.shape = journal.shape
        self.n_points = math.prod(self.shape)
        self.tile_size, self.n_tiles = journal.tile_size, journal.n_tiles
        self._vars = list(journal.variables)
        self._extra = {v: journal.variables[v][1] for v in self._vars}
        self._done = journal.done
        self._unapplied: dict[int, dict[str, np.ndarray]] = {}
        self._attrs_pending: dict[str, Any] = {}
        self._last_apply = time.monotonic()
        self._failed = False  # a write failed: the file waits for the next resume
        self._closed = False
        self._derived_pending = False

    @classmethod
    def create(cls, path: str | os.PathLike, *, axes: Sequence[Axis], variables: Sequence[Variable],
               extra_coords: dict[str, tuple[Any, str, str]], tile_size: int, config: dict,
               config_text: str, attrs: dict) -> SweepStore:
        """Create a new sweep file and its journal; an existing one is the caller's to delete or resume."""
        path = os.fspath(path)
        config_json = _canonical(config)
        _validate(axes, variables, extra_coords, tile_size)
        for k in attrs:
            if k in _RESERVED:
                raise StoreError(f"attribute {k!r} is reserved")
        root = {k: _attr(v) for k, v in attrs.items()}
        parent = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(parent):
            raise StoreError(f"cannot create {path}: directory {parent} does not exist")
        lock = _Lock(path)
        lock.acquire(path)  # first, so a file in use reports its writer rather than "exists"
        j = journal_path(path)
        if os.path.lexists(path) or os.path.isdir(j):
            lock.release()
            what = path if os.path.lexists(path) else f"{j} (an interrupted sweep)"
            raise StoreError(f"{what} already exists; delete it or resume it")
        try:
            _clean_leftovers(path)
            os.mkdir(j + ".tmp")
            skel = os.path.join(j + ".tmp", _SKELETON)
            try:
                f = h5py.File(skel, "w-", libver=("v108", "v108"), locking="best-effort")
            except OSError as e:
                raise StoreError(f"cannot create {path}: {e}") from None
            try:
                _build(f, axes, variables, extra_coords, tile_size)
                f.attrs.update({"config_json": config_json, "config_text": config_text,
                                "config_hash": hashlib.sha256(config_json.encode()).hexdigest()})
                f.attrs.update(root)
            finally:
                f.close()
            _fsync_file(skel)
            _fsync_dir(j + ".tmp")
            os.rename(j + ".tmp", j)
            _fsync_dir(parent)
            _copy_durable(os.path.join(j, _SKELETON), path)
            return cls(path, _Journal.read(path, discard_damaged=False), lock)
        except BaseException as e:
            for d in (j + ".tmp", j):
                shutil.rmtree(d, ignore_errors=True)
            for p in (path, path + ".tmp"):
                with contextlib.suppress(OSError):
                    os.unlink(p)
            lock.release()
            if isinstance(e, OSError):
                raise StoreError(f"cannot create {path}: {e.strerror or e}") from None
            raise

    @classmethod
    def resume(cls, path: str | os.PathLike, *, config: dict) -> SweepStore:
        """Reopen a sweep file for writing if it was made for the same ``config``.

        Recovers first: tiles in the journal but not yet in the file are
        merged, and a file an interrupted write left damaged is rebuilt from
        the journal (one line on stderr says what was recovered).
        """
        path = os.fspath(path)
        new_json = _canonical(config)
        if not exists(path):
            raise StoreError(f"cannot resume {path}: no such file")
        lock = _Lock(path)
        lock.acquire(path)
        try:
            try:
                jr = _recover(path)
            except OSError as e:
                raise _disk_error(path, "recovering the file", e) from None
            stored_json = jr.root_attrs["config_json"]
            if stored_json != new_json:
                diffs = _config_differences(json.loads(stored_json), json.loads(new_json))
                shown = "; ".join(f"{k} {a} != {b}" for k, a, b in diffs[:5])
                more = f"; and {len(diffs) - 5} more" if len(diffs) > 5 else ""
                raise ConfigMismatch(f"config differs: {shown}{more}", diffs)
            return cls(path, jr, lock)
        except BaseException:
            lock.release()
            raise

    def tile_range(self, tile: int) -> tuple[int, int]:
        """Flat ``[start, stop)`` of a tile in C order over the axes."""
        if not 0 <= tile < self.n_tiles:
            raise IndexError(f"tile {tile} out of range [0, {self.n_tiles})")
        return self._j.tile_range(tile)

    @property
    def variables(self) -> tuple[str, ...]:
        """The names of the sweep's per-point variables."""
        return tuple(self._j.variables)

    def done(self) -> np.ndarray:
        return self._done.copy()

    def pending(self) -> list[int]:
        return [int(t) for t in np.flatnonzero(~self._done)]

    def begin_run(self, executor: str, workers: int) -> None:
        """Record who is computing the pending tiles, for ``helijax status``."""
        info = {"pid": os.getpid(), "host": socket.gethostname(), "start": time.time(), "executor": executor,
                "workers": int(workers), "done_at_start": int(self._done.sum())}
        with contextlib.suppress(OSError):  # a convenience: never fail a run for it
            _write_atomic(os.path.join(self._j.dir, "run.json"), [json.dumps(info).encode()])

    def write_tile(self, tile: int, data: dict[str, np.ndarray]) -> None:
        """Store one tile: it counts as done once its journal record is synced to disk.

        A full disk raises a one-line :class:`StoreError`; every finished tile stays safe.
        """
        start, stop = self.tile_range(tile)
        if set(data) != set(self._vars):
            raise ValueError(f"tile data must have exactly the variables {sorted(self._vars)}, got {sorted(data)}")
        arrays = {}
        for name in self._vars:
            arr = np.asarray(data[name])
            want = (stop - start, *self._extra[name])
            dt = self._j.variables[name][0]
            if arr.shape != want:
                raise ValueError(f"tile {tile}: {name} has shape {arr.shape}, expected {want}")
            if not np.can_cast(arr.dtype, dt, "same_kind"):
                raise ValueError(f"tile {tile}: {name} is {arr.dtype}, cannot store as {dt}")
            arrays[name] = np.ascontiguousarray(arr, dtype=dt)
        rec = os.path.join(self._j.dir, _record_name(tile))
        try:
            _write_atomic(rec, _encode_tile(tile, arrays))
        except OSError as e:
            self._failed = True
            raise _disk_error(self.path, f"writing tile {tile}", e) from None
        self._j.records[tile] = rec
        self._done[tile] = True
        self._unapplied[tile] = arrays
        if time.monotonic() - self._last_apply >= self.apply_interval:
            self._apply()

    def _apply(self) -> bool:
        if self._failed:
            return False
        if not (self._unapplied or self._attrs_pending):
            return True
        try:
            ok = self._j.apply(self._unapplied, self._attrs_pending)
        except BaseException as e:  # e.g. a full disk, or a second Ctrl-C inside the update
            self._failed = True  # the file may be half updated: the next open rebuilds it from the journal
            if isinstance(e, OSError):
                raise _disk_error(self.path, "updating the file from its journal", e) from None
            raise
        self._last_apply = time.monotonic()
        if ok:
            self._unapplied, self._attrs_pending = {}, {}
        return ok

    def read(self, names: Sequence[str]) -> dict[str, np.ndarray]:
        """Whole variables as they stand (fill where a tile is pending): the skeleton plus every
        finished tile, from the journal (never from the file being updated)."""
        names = list(names)
        unknown = [n for n in names if n not in self._j.variables]
        if unknown:
            raise StoreError(f"no variable {unknown[0]!r} in {self.path}")
        with h5py.File(os.path.join(self._j.dir, _SKELETON), "r") as f:
            out = {n: f[n][...] for n in names}
        for tile, rec in self._j.records.items():
            arrays = self._unapplied.get(tile)
            if arrays is None:
                got = _read_record(rec)
                if got is None:
                    raise StoreError(f"journal record {rec} was damaged after it was checked")
                arrays = got[1]
            start, stop = self.tile_range(tile)
            for n in names:
                out[n].reshape(-1, *self._extra[n])[start:stop] = arrays[n]
        return out

    def require_derived(self) -> None:
        """Keep the journal (at close, and when a reader loads the file) until :meth:`write_derived`
        has run: the sweep is not finished before."""
        if not os.path.exists(os.path.join(self._j.dir, _DERIVED_REQUIRED)):
            _write_atomic(os.path.join(self._j.dir, _DERIVED_REQUIRED), [b"1\n"])

    def write_derived(self, datasets: Mapping[str, tuple[Sequence[str], np.ndarray, dict]],
                      coords: Mapping[str, tuple[Any, str, str]] | None = None) -> None:
        """Store datasets computed from the whole sweep (at its end), replacing earlier ones.

        They go to the journal first (one checksummed record, written whole or
        not at all) and then into the file; a crash at any point keeps every
        finished tile, and a rerun (``--resume``) computes and writes them again.

        Arguments:
            datasets: name -> (dims, array, attrs); dims name the axes, extra
                dimensions of the sweep, or ``coords``.
            coords: the new dimensions, dim -> (values, units, long_name).
        """
        with h5py.File(os.path.join(self._j.dir, _SKELETON), "r") as f:
            # A finished file's copy may hold earlier derived dimensions: those are replaced, not kept.
            old = json.loads(f.attrs.get("helijax_derived", "{}") or "{}").get("coords", [])
            known = {n: f[n].shape[0] for n in f
                     if isinstance(f[n], h5py.Dataset) and f[n].is_scale and n not in old}
        coords = dict(coords or {})
        for n, (dims, arr, _) in datasets.items():
            arr = np.asarray(arr)
            if n in self._j.variables or n in self._j.axes:
                raise StoreError(f"derived dataset {n!r} is already a variable or axis of the sweep")
            if arr.dtype.kind not in "iuf" or arr.ndim != len(dims):
                raise StoreError(f"derived dataset {n!r}: need a numeric array with one dim name per axis, "
                                 f"got dtype {arr.dtype}, shape {arr.shape}, dims {tuple(dims)}")
            for d, k in zip(dims, arr.shape):
                want = len(coords[d][0]) if d in coords and d not in known else known.get(d)
                if want != k:
                    raise StoreError(f"derived dataset {n!r}: dim {d!r} has length {k}, expected {want}")
        derived = Derived({n: (tuple(d), np.asarray(a), dict(at)) for n, (d, a, at) in datasets.items()}, coords)
        try:
            _write_atomic(os.path.join(self._j.dir, _DERIVED), derived.encode())
        except OSError as e:
            self._failed = True
            raise _disk_error(self.path, "writing the derived datasets", e) from None
        self._derived_pending = True
        if self._apply():
            try:
                ok = self._j.apply_derived()
            except BaseException as e:
                self._failed = True
                if isinstance(e, OSError):
                    raise _disk_error(self.path, "writing the derived datasets into the file", e) from None
                raise
            self._derived_pending = not ok

    def set_attrs(self, **attrs: Any) -> None:
        """Record provenance that changes during the run (end time, wall time)."""
        for k, v in attrs.items():
            if k in _RESERVED:
                raise StoreError(f"attribute {k!r} is reserved")
            _attr(v)
        self._j.run_attrs.update(attrs)
        self._attrs_pending.update(attrs)
        try:
            _write_atomic(os.path.join(self._j.dir, "attrs.json"), [json.dumps(self._j.run_attrs).encode()])
        except OSError as e:
            if not self._failed:  # after a failed write, the first error is the one to report
                self._failed = True
                raise _disk_error(self.path, "writing attributes", e) from None

    def attr(self, name: str, default: Any = None) -> Any:
        """A root attribute, or ``default`` if absent."""
        if name in self._j.run_attrs:
            return self._j.run_attrs[name]
        return self._j.root_attrs.get(name, default)

    def close(self) -> None:
        """Bring the HDF5 file up to date; drop the journal if the sweep is complete."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._failed:
                return
            ok = self._apply()
            for _ in range(20):  # a reader holds the file: wait a little for it
                if ok:
                    break
                time.sleep(0.1)
                ok = self._apply()
            if ok and self._derived_pending:
                for _ in range(20):
                    if self._j.apply_derived():
                        self._derived_pending = False
                        break
                    time.sleep(0.1)
            if not ok or self._derived_pending:
                _notice(f"{self.path} is open in a reader: {len(self._unapplied)} finished tiles stay in "
                        f"{self._j.dir} and are merged on the next resume or load")
            elif self._j.finished():
                self._j.drop()
        except StoreError as e:
            _notice(str(e))
        finally:
            self._lock.release()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _disk_error(path: str, what: str, e: BaseException) -> StoreError:
    first = (str(e).splitlines() or [type(e).__name__])[0]
    if _is_disk_full(e):
        return StoreError(f"disk full while {what} of {path}: every finished tile is safe in "
                          f"{journal_path(path)}; free space and rerun with --resume")
    return StoreError(f"{what} of {path} failed ({getattr(e, 'strerror', None) or first}); every finished tile "
                      f"is safe in {journal_path(path)}; rerun with --resume")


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


def _lock_owner(path: str) -> tuple[int, str, bool | None] | None:
    """``(pid, host, alive)`` of the writer named by the lock (alive None: another host), or None."""
    try:
        with open(path + ".lock") as f:
            pid_s, host = f.read().split()
        pid = int(pid_s)
    except (OSError, ValueError):
        return None
    if host != socket.gethostname():
        return pid, host, None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid, host, False
    except PermissionError:
        pass
    return pid, host, True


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
