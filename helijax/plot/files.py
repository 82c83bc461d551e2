"""Every figure that applies to a file, as PNGs (:func:`plot_file`), and continuation curves drawn over a map.
"""

from __future__ import annotations


import os
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _backend  # noqa: F401  (first: a headless backend where there is no display)
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from .._store import RUNS_FORMAT, load  # noqa: E402
from ._style import _DPI, _legend, _state_names, _sweep_axes
from .ensembles import fraction_map, fraction_plot, is_case_axis, n_attractors_map, outcome_points
from .maps import basin_map, lyapunov_map, regime_map, spectrum_plot
from .runs import phase_portrait, timeseries_plot

def _ensemble_jobs(ds, axes: list[str], suffix: str) -> list[tuple[str, Any]]:
    """The figures of an ensemble sweep (a ``member`` dimension)."""
    jobs = []
    one = ds.isel(member=0)  # one orbit per point, as a plain sweep would show it
    if len(axes) == 1:
        jobs.append(("fractions", lambda: fraction_plot(ds)))
        if "attractor_fraction" in ds:
            jobs.append(("attractor_fractions", lambda: fraction_plot(ds, "attractor")))
        if "lyapunov" in ds:
            jobs.append(("spectrum_member0", lambda: spectrum_plot(
                one, exponents=[e for e in (1, 2) if e in ds["exponent"].values.tolist()])))
    elif len(axes) == 2:
        cases = [a for a in axes if is_case_axis(ds[a].values)]
        if cases:  # a few uneven values (the gains k): points per case, pooled over the other axis
            jobs.append((f"outcomes_vs_{_safe(cases[0])}{suffix}", lambda: outcome_points(ds, cases[0])))
        else:
            jobs.append((f"chaotic_fraction_map{suffix}", lambda: fraction_map(ds)))
        if "n_attractors" in ds:
            jobs.append((f"n_attractors_map{suffix}", lambda: n_attractors_map(ds)))
        if "regime" in ds:
            jobs.append((f"regime_map_member0{suffix}", lambda: regime_map(one)))
    return jobs


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "run"


def _stem(path: str) -> str:
    base = os.path.basename(path)
    for ext in (".h5", ".hdf5", ".nc", ".he5"):
        if base.lower().endswith(ext):
            return base[: -len(ext)]
    return os.path.splitext(base)[0]


def _jobs(ds) -> list[tuple[str, Any]]:
    """(file suffix, figure factory) for every figure that applies to ``ds``."""
    if ds.attrs.get("helijax_format") == RUNS_FORMAT or "trajectory" in ds:
        comps = [str(c) for c in ds["component"].values]
        phase = [c for c in ("omega_x", "omega_y", "omega_z") if c in comps]
        if len(phase) < 3:
            phase = comps[:3]
        jobs, used = [], set()
        for run in [str(r) for r in ds["run"].values]:
            tag = _safe(run)
            while tag in used:
                tag += "_"
            used.add(tag)
            jobs.append((f"timeseries_{tag}", lambda run=run: timeseries_plot(ds, run)))
            if len(phase) >= 2:
                jobs.append((f"phase_portrait_{tag}", lambda run=run: phase_portrait(ds, run, phase)))
        return jobs
    axes = _sweep_axes(ds)
    suffix = ""
    if len(axes) == 3:  # maps of the middle slice of the third axis
        i = ds.sizes[axes[2]] // 2
        ds = ds.isel({axes[2]: i})
        suffix = f"_{_safe(axes[2])}{i}"
        axes = axes[:2]
    if "member" in ds.dims:
        return _ensemble_jobs(ds, axes, suffix)
    jobs = []
    if len(axes) == 1:
        if "lyapunov" in ds:
            jobs.append(("spectrum", lambda: spectrum_plot(ds, exponents=[e for e in (1, 2)
                                                                          if e in ds["exponent"].values.tolist()])))
        if "regime" in ds:
            jobs.append(("regime_map", lambda: regime_map(ds)))
    elif len(axes) == 2:
        if "lyapunov" in ds:
            jobs.append((f"lyapunov_map{suffix}", lambda: lyapunov_map(ds)))
        if "regime" in ds:
            jobs.append((f"regime_map{suffix}", lambda: regime_map(ds)))
            if "equilibrium" in ds or all(a in _state_names(ds) for a in axes):
                jobs.append((f"basin_map{suffix}", lambda: basin_map(ds)))
    return jobs


#: Line styles of two-parameter bifurcation curves, by kind.
CURVE_STYLES: dict[str, dict[str, Any]] = {"fold": {"color": "black", "linestyle": "-"},
                                           "hopf": {"color": "magenta", "linestyle": "--"},
                                           "neimark_sacker": {"color": "cyan", "linestyle": "--"},
                                           "cycle_fold": {"color": "black", "linestyle": "-."},
                                           # white shows on every regime colour; the black edge shows it on the
                                           # legend's white background too
                                           "period_doubling": {"color": "white", "linestyle": ":",
                                                               "path_effects": [patheffects.withStroke(
                                                                   linewidth=2.6, foreground="black")]}}


def draw_curves(ax, curves: Sequence[Any], x_name: str | None = None, y_name: str | None = None) -> None:
    """Draw two-parameter bifurcation curves (``Curve`` objects or ``load_curves`` dicts) over a 2-D map.

    A curve over ``(x_name, y_name)`` swapped is drawn transposed; one over
    other parameters is skipped. The map's legend gains one entry per kind.
    """
    kinds = []
    limits = ax.get_xlim(), ax.get_ylim()  # the map's extent: a curve's last point may lie past its edge
    for c in curves:
        pts = np.asarray(c["points"] if isinstance(c, dict) else c.points)
        names = tuple(c["parameters"] if isinstance(c, dict) else c.parameters)
        kind = c["kind"] if isinstance(c, dict) else c.kind
        if x_name is not None and names != (x_name, y_name):
            if names != (y_name, x_name):
                continue
            pts = pts[:, ::-1]
        ax.plot(pts[:, 0], pts[:, 1], linewidth=1.4, zorder=5, **CURVE_STYLES.get(kind, {"color": "k"}))
        if kind not in kinds:
            kinds.append(kind)
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    leg = ax.get_legend()
    handles = list(leg.legend_handles) if leg is not None else []
    handles += [Line2D([], [], linewidth=1.4, label=f"{k} curve", **CURVE_STYLES.get(k, {"color": "k"}))
                for k in kinds]
    _legend(ax, handles, leg.get_title().get_text() if leg is not None else None)


def plot_file(path: str | os.PathLike, out_dir: str | os.PathLike | None = None,
              overlay: str | os.PathLike | None = None) -> list[str]:
    """Write every figure that applies to a sweep or runs file as PNG; returns their paths.

    Sweep, 1-D: ``<stem>_spectrum.png``, ``<stem>_regime_map.png``; 2-D:
    ``<stem>_lyapunov_map.png``, ``<stem>_regime_map.png`` and, with an
    ``equilibrium`` variable or two state axes, ``<stem>_basin_map.png``
    (3-D: those of the middle slice of the third axis, suffixed
    ``_<axis><index>``). Runs: ``<stem>_timeseries_<run>.png`` and
    ``<stem>_phase_portrait_<run>.png`` per run. ``out_dir`` defaults to the
    file's directory and is created if missing. ``overlay``: a curves file
    (``helijax continue --curves``) whose curves are drawn over the 2-D maps.
    """
    path = os.fspath(path)
    ds = load(path)
    curves = None
    if overlay is not None:
        from .._bifurcation.continuation import load_curves

        curves = load_curves(os.fspath(overlay))
    out_dir = os.fspath(out_dir) if out_dir is not None else os.path.dirname(os.path.abspath(path))
    os.makedirs(out_dir, exist_ok=True)
    stem = _stem(path)
    written = []
    for suffix, make in _jobs(ds):
        fig = make()
        if curves is not None and suffix.startswith(("regime_map", "lyapunov_map")) and len(_sweep_axes(ds)) == 2:
            draw_curves(fig.axes[0], curves, *_sweep_axes(ds)[:2])
        try:
            out = os.path.join(out_dir, f"{stem}_{suffix}.png")
            fig.savefig(out, dpi=_DPI)
            written.append(out)
        finally:
            plt.close(fig)
    return written
