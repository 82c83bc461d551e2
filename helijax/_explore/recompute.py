"""Recompute one cell of a sweep file from its stored config, through the sweep's own per-point path.

The file's config (``config_json``) rebuilds the :class:`~helijax.SweepSpec`
(:func:`spec_from_config`), checked to give back the very same config; a cell
is then one lane of the sweep's :class:`TileRunner`: the native Lyapunov
kernel, the refinement reruns, the evidence window and the per-point outputs,
the code that wrote the file. Its values therefore agree with the stored ones
bit for bit, with one condition the sweep itself sets: the per-point outputs
(``regime``, ``omega_growth``, ...) are computed by XLA, vmapped over the
tile's lanes padded to a power of two, and XLA's reductions round differently
for different batch sizes (measured: ``omega_growth`` of a 400-lane tile
differs in its last bits when recomputed alone). :class:`CellRunner` therefore
pads its one lane to the width its tile had in the sweep (the tile's lane
count, and at each refinement level the count of the tile's lanes rerun there,
read from the stored ``dt``). Whatever still differs is shown, never hidden.

The page never sends parameters: only a lane index of the opened file, which
:meth:`Recomputer.cell` checks, so nothing but the file's own cells can run.

Fields: a file whose config names the helicopter model (``helicopter-eq12``)
is recomputed here. Another model name is looked up as an importable
``module:attribute``; this helijax's sweep layer sweeps only the helicopter
(issue 24), so such a file is shown without recomputation, and
:func:`recompute_unavailable` says why on the page.
"""

from __future__ import annotations

import os
import json
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from . import _deps

HELICOPTER = _deps.HELICOPTER_KEY
#: Samples of the orbit shown (whole run, every component).
ORBIT_SAMPLES = 8192


def spec_from_config(config: dict) -> Any:
    """The :class:`~helijax.SweepSpec` a stored config was written by (ValueError where it cannot be rebuilt)."""
    order = list(config["axis_order"])
    axes = tuple(_deps.Axis(n, tuple(float(v) for v in config["axes"][n])) for n in order)
    # The config stores every parameter of the model; the swept ones are axes, not fixed values.
    params = {k: v for k, v in config["params"].items() if k not in order}
    kw: dict[str, Any] = {k: config[k] for k in ("name", "k", "dt", "t_transient", "t_measure", "t_renorm",
                                                 "n_blocks", "tile_size", "refine", "backend", "dtype",
                                                 "early_exit")}
    kw.update(y0=tuple(config["y0"]), outputs=tuple(config["outputs"]),
              equilibria={k: tuple(v) for k, v in config.get("equilibria", {}).items()})
    if config.get("round_times"):
        kw["round_times"] = True
        kw["time_note"] = config.get("time_note", "")
    for k in ("evidence_observable", "evidence_budget"):
        if k in config:
            kw[k] = config[k]
    if config.get("ensemble") is not None:
        kw["ensemble"] = _deps.Ensemble.from_dict(config["ensemble"])
    spec = _deps.SweepSpec(axes=axes, params=params, model=config.get("model"), **kw)
    back = json.loads(json.dumps(spec.config()))
    differs = sorted(k for k in set(back) | set(config) if back.get(k) != config.get(k))
    if differs:
        raise ValueError(f"the file's config does not rebuild the same sweep here (differs in {', '.join(differs)})")
    return spec


def recompute_unavailable(config: dict) -> str | None:
    """Why a file's cells cannot be recomputed here (None: they can)."""
    model = str(config.get("model", HELICOPTER))
    try:
        _deps.resolve_model(model)
    except Exception as e:  # noqa: BLE001 - any import failure is the reason shown
        return f"the file's model {model!r} cannot be imported here ({str(e).splitlines()[0]})"
    try:
        spec_from_config(config)
    except Exception as e:  # noqa: BLE001
        return f"the file's config cannot be rebuilt here: {str(e).splitlines()[0]}"
    return None


class CellRunner(_deps.TileRunner):
    """The sweep's :class:`TileRunner` for one lane, its per-point outputs padded as its tile was."""

    def __init__(self, spec, pads: list[int]):
        super().__init__(spec, pads=pads)


def _bits(a: np.ndarray, dtype) -> bytes:
    return np.ascontiguousarray(np.asarray(a).astype(dtype, copy=False)).tobytes()


class Recomputer:
    """Recomputes cells of one file; a cell is a flat lane index of the file, nothing else.

    Arguments:
        mapfile: the :class:`~helijax._explore.data.MapFile`.
    """

    def __init__(self, mapfile):
        self.file = mapfile
        self.reason = recompute_unavailable(mapfile.config)
        self.spec = None if self.reason else spec_from_config(mapfile.config)
        self._lock = threading.Lock()
        self._runners: dict[tuple[int, ...], CellRunner] = {}

    @property
    def available(self) -> bool:
        return self.reason is None

    def names(self) -> list[str]:
        """The per-lane variables the sweep stores (what a recomputation is compared on)."""
        return [v.name for v in _deps.sweep_variables(self.spec)]

    def pads(self, lane: int) -> list[int]:
        """The batch width of the lane's tile at each refinement level, as the sweep ran it."""
        f, spec = self.file, self.spec
        lo = (lane // f.tile_size) * f.tile_size
        hi = min(lo + f.tile_size, f.n_lanes)
        widths = [len(_deps.bucket(hi - lo))]
        dt = None
        if "dt" in f.ds:
            dt = np.asarray(f.ds["dt"].values, float).reshape(-1)[lo:hi]
        for level in range(1, spec.refine + 1):
            if dt is None:
                widths.append(8)
                continue
            n = int(np.sum(dt <= spec.benettin(level).dt * (1 + 1e-9)))
            widths.append(len(_deps.bucket(max(n, 1))))
        return widths

    def cell(self, lane: int, *, orbit: bool = True, evidence: bool = True) -> dict[str, Any]:
        """Recompute lane ``lane`` of the file: outputs, agreement with the file, orbit, evidence."""
        if not self.available:
            raise ValueError(f"recomputation is not available: {self.reason}")
        if isinstance(lane, bool) or not isinstance(lane, (int, np.integer)) or not 0 <= lane < self.file.n_lanes:
            raise ValueError(f"no such cell: {lane!r}")
        lane = int(lane)
        spec = self.spec
        with self._lock:
            t0 = time.perf_counter()
            pads = self.pads(lane)
            runner = self._runners.get(tuple(pads))
            if runner is None:
                runner = self._runners[tuple(pads)] = CellRunner(spec, pads)
            out = runner(np.array([lane]))
            out = {k: np.asarray(v)[0] for k, v in out.items()}
            t_point = time.perf_counter() - t0
            res: dict[str, Any] = {"lane": lane, "outputs": out, "wall_point_s": t_point, "pads": pads}
            res["agreement"] = self.agreement(lane, out)
            y0, pv = spec.point_inputs(np.array([lane]))
            params = spec.make_params(**pv)
            res["y0"] = y0[0]
            dt = float(out.get("dt", spec.dt))
            res["dt_used"] = dt
            if orbit:
                t1 = time.perf_counter()
                res["orbit"] = self.orbit(y0, params, dt)
                res["wall_orbit_s"] = time.perf_counter() - t1
            if evidence and int(out["status"]) == int(_deps.Status.OK):
                t1 = time.perf_counter()
                # the windows depend on the exponents' label, as in the sweep (evidence_batch's chaotic)
                chaotic = bool(runner.exponent_chaotic[0]) if spec.uses_evidence else \
                    int(out["regime"]) == int(_deps.Regime.CHAOTIC)
                res["evidence"] = self.evidence(out["final_state"], params, dt, chaotic=chaotic)
                res["wall_evidence_s"] = time.perf_counter() - t1
            res["wall_s"] = time.perf_counter() - t0
        return res

    def agreement(self, lane: int, out: dict[str, np.ndarray]) -> list[dict[str, Any]]:
        """Per stored variable: the stored and recomputed values and whether their bits agree."""
        names = [n for n in self.names() if n in out]
        stored = self.file.lane_values(lane, names)
        computed = bool(self.file.computed().reshape(-1)[lane])
        rows = []
        for n in names:
            if n not in stored:
                continue
            s = stored[n]
            r = np.asarray(out[n])
            same = s.shape == r.shape and _bits(s, s.dtype) == _bits(r, s.dtype)
            rows.append({"name": n, "stored": s, "recomputed": r.astype(s.dtype, copy=False), "same": same,
                         "computed": computed})
        return rows

    def orbit(self, y0: np.ndarray, params, dt: float, components=None, into: dict | None = None) -> dict:
        """The orbit from the cell's initial state over the sweep's whole run, sampled every few steps.

        ``components``: the state components to record (default all); ``into``: an orbit of this cell
        to add them to. A component not recorded yet is NaN. Returns ``{"t", "y", "have", "status",
        "t_transient"}``.
        """
        spec = self.spec
        names = list(spec.model.state_names)
        comps = [names.index(c) if isinstance(c, str) else int(c) for c in (components or names)]
        t_end = spec.t_transient + spec.t_measure
        steps = int(round(t_end / dt))
        # A sample every ss steps over the whole run (the last < ss steps are not drawn).
        ss = max(1, math.ceil(steps / ORBIT_SAMPLES))
        n = max(256, steps // ss)
        axes = _deps.batch_axes(params)
        backend = spec.config()["backend"]
        if into is None:
            t = np.concatenate([[0.0], (np.arange(n) + 1) * ss * dt])
            ys = np.full((n + 1, len(names)), np.nan)
            ys[0] = np.asarray(y0, float).reshape(-1)
            into = {"t": t, "y": ys, "have": set(), "status": 0, "t_transient": spec.t_transient}
        todo = [o for o in comps if o not in into["have"]]

        def one(o: int):
            ev = _deps.EvidenceSpec(observable=o, n_samples=n)
            return _deps.window_series(spec.model.field, np.asarray(y0, float), params, np.zeros(1), dt, ss, ev,
                                       in_axes=axes, backend=backend)

        # One component per call (the recorder keeps one); the calls run on the cores side by side
        # (the native kernels release the GIL).
        with ThreadPoolExecutor(max_workers=max(1, min(len(todo) or 1, len(os.sched_getaffinity(0))))) as pool:
            got = list(pool.map(one, todo))
        for o, (x, _, st) in zip(todo, got):
            into["y"][1:, o] = x[0]
            into["have"].add(o)
            into["status"] = max(into["status"], int(st[0]))
        return into

    def evidence_spec(self):
        spec = self.spec
        if spec.uses_evidence:
            return spec.evidence_spec()
        return _deps.EvidenceSpec(observable=_deps.observable_index(spec.evidence_observable, spec.model.state_names),
                                  budget=spec.evidence_budget)

    def evidence(self, y_end: np.ndarray, params, dt: float, chaotic: bool = False) -> dict[str, Any]:
        """The evidence of the orbit (helijax._analysis.evidence) from the Lyapunov run's end, with the window's series
        (``chaotic``: whether the exponents call the orbit chaotic, as the sweep passed it)."""
        spec = self.spec
        ev_spec = self.evidence_spec()
        axes = _deps.batch_axes(params)
        t_end = spec.t_transient + spec.t_measure
        backend = spec.config()["backend"]
        y = np.asarray(y_end, float)[None]
        ev = _deps.evidence_batch(spec.model.field, y, params, np.array([t_end]), dt, spec.t_measure, ev_spec,
                                  in_axes=axes, backend=backend, chaotic=np.array([chaotic]))
        steps = ev_spec.sample_steps(spec.t_measure, dt)
        t_win = steps * ev_spec.n_samples * dt
        windows = max(1, int(round(float(ev["t_evidence"][0]) / t_win)))
        # The series of the window whose evidence counts (the last one run).
        t = np.array([t_end])
        x = None
        for _ in range(windows):
            x, y, _st = _deps.window_series(spec.model.field, y, params, t, dt, steps, ev_spec, in_axes=axes,
                                            backend=backend)
            t = t + t_win
        x = np.asarray(x[0], float)
        dt_s = steps * dt
        m = x.size
        w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(m) / m)
        xc = x - np.sum(w * x) / np.sum(w) if np.all(np.isfinite(x)) else np.zeros(m)
        amp = 2 * np.abs(np.fft.rfft(w * xc)) / np.sum(w)
        freq = np.fft.rfftfreq(m, dt_s)
        f1 = float(ev["frequency"][0, 0])
        flags = int(ev["flags"][0])
        return {
            "observable": spec.model.state_names[ev_spec.observable],
            "frequency": ev["frequency"][0], "amplitude": ev["amplitude"][0],
            "base_frequency": ev["base_frequency"][0], "k01": float(ev["k01"][0]),
            "flags": flags, "flags_text": _deps.EvidenceFlag.describe(flags),
            "converging": bool(ev["converging"][0]), "t_evidence": float(ev["t_evidence"][0]),
            "windows": windows, "window_s": t_win, "tolerance_hz": 0.5 / (m * dt_s),
            "spectrum_freq": freq, "spectrum_amp": amp,
            "thirds": _thirds(x, f1, dt_s), "series": x, "series_dt": dt_s,
            "stored_in_file": spec.uses_evidence,
        }


def _thirds(x: np.ndarray, f1: float, dt_s: float) -> list[float]:
    """The amplitude of the strongest line in each third of the window (helijax._analysis.evidence.amplitude_trend's)."""
    m = x.size
    h = m // 3
    if not np.all(np.isfinite(x)) or h < 2:
        return [math.nan] * 3
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(h) / h)
    t = np.arange(h) * dt_s
    out = []
    for k in range(3):
        th = x[k * h:(k + 1) * h]
        th = th - th.mean()
        if math.isfinite(f1):
            out.append(float(2 * abs(np.sum(w * th * np.exp(-2j * np.pi * f1 * t))) / np.sum(w)))
        else:
            out.append(float(0.5 * (th.max() - th.min())))
    return out


def _num(v: Any) -> str:
    return repr(float(v))


def point_command(spec, lane: int, dt_used: float | None = None) -> str:
    """The ``helijax point`` command line that reruns a lane's point (a single orbit, no early exit)."""
    params, y0 = spec.point(np.unravel_index(int(lane), spec.lane_shape))
    if spec.model.config_name != HELICOPTER:  # `helijax point` knows the helicopter only: the Python call instead
        mod, _, attr = (spec.model.path or "").partition(":")
        b = spec.benettin(0)
        fixed = {k: float(np.asarray(getattr(params, k))) for k in spec.model.param_names}
        return (f"python -c \"import importlib, helijax as hj; m = getattr(importlib.import_module('{mod}'), '{attr}'); "
                f"r = hj.lyapunov_spectrum(m.field, {[float(v) for v in y0]}, m.make(**{fixed}), k={spec.k}, "
                f"dt={_num(dt_used if dt_used else b.dt)}, t_transient={_num(b.t_transient)}, "
                f"t_measure={_num(b.t_measure)}, t_renorm={_num(b.t_renorm)}, n_blocks={b.n_blocks}); "
                "print(r.exponents, r.stderr)\"")
    base = _deps.HeliParams().to_dict()
    mine = params.to_dict()
    parts = ["helijax", "point", "--lyapunov"]
    for name in _deps.PARAM_NAMES:
        if name not in mine:
            continue
        v = mine[name]
        if isinstance(v, str):
            if base.get(name) != v:
                parts += [f"--{name}", v]
            continue
        v = float(np.asarray(v))
        if name not in base or isinstance(base[name], str) or float(np.asarray(base[name])) != v:
            parts += [f"--{name}", _num(v)]
    parts += ["--y0", *(_num(v) for v in y0)]
    b = spec.benettin(0)
    parts += ["--n-exponents", str(spec.k), "--dt", _num(dt_used if dt_used else b.dt),
              "--t-transient", _num(b.t_transient), "--t-measure", _num(b.t_measure),
              "--t-renorm", _num(b.t_renorm), "--n-blocks", str(b.n_blocks)]
    if spec.uses_evidence:
        parts += ["--observable", spec.evidence_observable, "--budget", _num(spec.evidence_budget)]
    return " ".join(parts)
