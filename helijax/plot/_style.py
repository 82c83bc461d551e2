"""The figures' shared style and helpers: regime colours, axis labels from the files' units, categories and meshes.
"""

from __future__ import annotations


import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _backend  # noqa: F401  (first: a headless backend where there is no display)
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402


#: Regime name (``flag_meanings`` of ``regime``) -> colour.
REGIME_COLOURS: dict[str, str] = {
    "sink": "#2166ac",
    "periodic": "#f2c12e",
    "quasi_periodic": "#4dac26",
    "chaotic": "#d7301f",
    "unbounded": "#7b3294",
    "diverged": "#111111",
    "undetermined": "#8c8c8c",
}
NOT_COMPUTED_COLOUR = "#e4e4e4"
NOT_COMPUTED = "not computed"
_DEFAULT_REGIMES = tuple(REGIME_COLOURS)
_EXTRA_COLOURS = ("#1b9e77", "#e6ab02", "#66a61e", "#e7298a", "#a6761d", "#666666")
# basin_map: known attractors, then the other categories.
_ATTRACTOR_COLOURS = ("#2166ac", "#35b7c4", "#f28e2b", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#9edae5")
_BASIN_OTHER = {
    "chaotic attractor": REGIME_COLOURS["chaotic"],
    "other attractor": "#e6ab02",
    "unbounded": REGIME_COLOURS["unbounded"],
    "diverged/undetermined": "#505050",
    NOT_COMPUTED: NOT_COMPUTED_COLOUR,
}
_LINE_COLOURS = ("#000000", "#d95f02", "#1b9e77", "#7570b3", "#e7298a")
_STATE_NAMES = ("omega_x", "omega_y", "omega_z", "a", "b")  # order of Eq. 12 (helijax._model.STATE_NAMES)


def _state_names(ds) -> tuple[str, ...]:
    """The state components of the file's model: its ``state`` coordinate (the helicopter's in older files)."""
    if "state" in ds.coords:
        return tuple(str(v) for v in ds["state"].values)
    return _STATE_NAMES
# "member": the ensemble of initial states; "regime", "attractor_id": the categories of the fractions.
_NON_AXIS_DIMS = ("exponent", "state", "tile", "member", "regime", "attractor_id", "peak")
_GREEK = {"alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "kappa", "lambda", "mu", "nu",
          "xi", "pi", "rho", "sigma", "tau", "phi", "chi", "psi", "omega", "Omega", "Phi", "Psi"}
_DPI = 120
_MAX_LINE_POINTS = 20_000
_MAX_3D_POINTS = 60_000


# --- labels ------------------------------------------------------------------------


def _symbol(name: str) -> str:
    """Mathtext for a parameter/state name (``omega_x`` -> ω_x, ``I_y`` -> I_y); else the name."""
    m = re.fullmatch(r"([A-Za-z]+)(?:_([A-Za-z0-9]+))?", name)
    if not m:
        return name
    base, sub = m.groups()
    base = "\\" + base if base in _GREEK else base if len(base) == 1 else rf"\mathrm{{{base}}}"
    if not sub:
        return f"${base}$"
    return f"${base}_{sub}$" if len(sub) == 1 else f"${base}_{{{sub}}}$"


def _units_suffix(units: Any) -> str:
    units = str(units or "").strip()
    return f" ({units})" if units and units != "1" else ""


def _coord_label(ds, name: str) -> str:
    """``long_name symbol (units)`` from the coordinate's attributes."""
    attrs = ds[name].attrs
    long_name = str(attrs.get("long_name") or "").strip()
    sym = _symbol(name)
    if long_name and re.search(rf"\b{re.escape(name)}\b", long_name):
        head = re.sub(rf"\b{re.escape(name)}\b", lambda _: sym, long_name)
    else:
        head = f"{long_name} {sym}" if long_name else sym
    return head + _units_suffix(attrs.get("units"))


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _title(ds, what: str) -> str:
    name = str(ds.attrs.get("sweep_name") or ds.attrs.get("name") or "").strip()
    head = f"{what}: {name}" if name else what
    if len(head) > 64 and name:  # a long description (e.g. a sequential file's members) would be clipped
        head = f"{what}:\n{name}"
    fixed = []
    for c in ds.coords:
        if ds[c].ndim == 0 and c not in _NON_AXIS_DIMS and np.asarray(ds[c].values).dtype.kind in "iuf":
            fixed.append(f"{_symbol(c)} = {_fmt(float(ds[c].values))}{_units_suffix(ds[c].attrs.get('units'))}")
    if fixed:
        head += "\nat " + ", ".join(fixed)
    return head


def _legend(ax, handles, title: str | None = None, **kw):
    """A legend outside the axes, to the right, so it never hides data."""
    kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0, "fontsize": "small",
          "title_fontsize": "small", "frameon": False, **kw}
    return ax.legend(handles=handles, title=title, **kw)


def _new_figure(ax, figsize) -> tuple[Figure, Any]:
    if ax is not None:
        return ax.figure, ax
    fig = plt.figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


# --- data helpers --------------------------------------------------------------------


def _sweep_axes(ds) -> list[str]:
    """The swept dimensions, in file order (those of ``regime`` or ``lyapunov``)."""
    for var in ("regime", "lyapunov", "kaplan_yorke", "max_abs", "final_state", "status"):
        if var in ds:
            return [d for d in ds[var].dims if d not in _NON_AXIS_DIMS]
    raise ValueError("not a sweep dataset: no regime, lyapunov, kaplan_yorke, max_abs, final_state or status")


def _require_axes(ds, n: int, what: str) -> list[str]:
    axes = _sweep_axes(ds)
    if len(axes) != n:
        extra = axes[n:] if len(axes) > n else []
        hint = f"; select a slice first, e.g. ds.isel({extra[0]}=0)" if extra else ""
        raise ValueError(f"{what} needs a {n}-D sweep, this one has axes {axes}{hint}")
    return axes


def _codes(da) -> np.ndarray:
    """Integer codes; NaN (plain CF decoding of a fill) becomes -1."""
    v = np.asarray(da.values)
    if v.dtype.kind == "f":
        v = np.where(np.isfinite(v), v, -1)
    return v.astype(np.int64)


def _flags(da, default: Sequence[str] = ()) -> dict[int, str]:
    """``flag_values`` -> ``flag_meanings`` of a variable."""
    meanings = str(da.attrs.get("flag_meanings", "")).split()
    values = da.attrs.get("flag_values")
    if not meanings:
        meanings = list(default)
        values = range(len(meanings))
    if values is None:
        values = range(len(meanings))
    values = np.atleast_1d(np.asarray(values)).tolist()
    return {int(v): m for v, m in zip(values, meanings)}


def _regime_label(name: str) -> str:
    return name.replace("_", "-")


def _regime_colour(name: str, i: int) -> str:
    return REGIME_COLOURS.get(name, _EXTRA_COLOURS[i % len(_EXTRA_COLOURS)])


def _regime_categories(ds, axes: Sequence[str]):
    """(category index per point over ``axes``, labels, colours); the last category is "not computed"."""
    da = ds["regime"].transpose(*axes)
    flags = _flags(da, _DEFAULT_REGIMES)
    codes = _codes(da)
    names = list(flags.values())
    labels = [_regime_label(n) for n in names] + [NOT_COMPUTED]
    colours = [_regime_colour(n, i) for i, n in enumerate(names)] + [NOT_COMPUTED_COLOUR]
    idx = np.full(codes.shape, len(names), np.int64)
    for i, code in enumerate(flags):
        idx[codes == code] = i
    return idx, labels, colours


def _edges(v) -> np.ndarray:
    """Cell edges around (possibly non-uniform) cell centres."""
    v = np.asarray(v, dtype=np.float64)
    if v.size == 1:
        h = 0.5 * abs(v[0]) if v[0] != 0 else 0.5
        return np.array([v[0] - h, v[0] + h])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _categorical_mesh(ax, xe, ye, idx2d: np.ndarray, colours: Sequence[str]):
    """``idx2d`` is (nx, ny); drawn with x horizontal."""
    cmap = ListedColormap(list(colours))
    norm = BoundaryNorm(np.arange(len(colours) + 1) - 0.5, len(colours))
    return ax.pcolormesh(xe, ye, idx2d.T, cmap=cmap, norm=norm, shading="flat", rasterized=True)


def _present_patches(idx: np.ndarray, labels: Sequence[str], colours: Sequence[str]) -> list[Patch]:
    present = set(np.unique(idx).tolist())
    return [Patch(facecolor=colours[i], edgecolor="0.3", linewidth=0.5, label=labels[i])
            for i in range(len(labels)) if i in present]


def _coverage_note(ds) -> str:
    if "regime" not in ds:
        return ""
    codes = _codes(ds["regime"])
    done = np.count_nonzero(codes >= 0)
    if done == codes.size:
        return ""
    pct = 100 * done / max(codes.size, 1)
    return f" ({math.floor(pct * 10) / 10:g}% computed)"  # rounded down: never "100%" when incomplete
