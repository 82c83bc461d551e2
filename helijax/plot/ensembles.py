"""Figures of ensembles: fractions of members per regime or attractor, with their intervals, and onset histograms.
"""

from __future__ import annotations


from collections.abc import Sequence

import numpy as np

from . import _backend  # noqa: F401  (first: a headless backend where there is no display)
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import BoundaryNorm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ._style import NOT_COMPUTED_COLOUR, REGIME_COLOURS, _ATTRACTOR_COLOURS, _EXTRA_COLOURS, _DEFAULT_REGIMES, _coord_label, _edges, _flags, _legend, _new_figure, _regime_colour, _regime_label, _require_axes, _sweep_axes, _title

# --- ensembles: fractions over the members of each point ---------------------------------


def _members_text(ds) -> str:
    """' over M members', or, for a file sampled sequentially (issue 27), the members its cells ran of the budget."""
    m = ds.sizes.get("member")
    if not m:
        return ""
    if "members_used" in ds:
        used = np.asarray(ds["members_used"].values)
        lo, hi = int(used.min()), int(used.max())
        if lo < m:
            run = f"{lo}" if lo == hi else f"{lo}-{hi}"
            return f" over {run} of {m} members (sequential)"
    return f" over {m} members"


def _regime_fractions(ds):
    """(fraction, low, high, names) over (*axes, regime): the file's ``regime_fraction`` or, where a file has
    only per-member regimes, the same computed here (Wilson 95 %, numerically diverged members left out)."""
    from .._analysis.stats import fractions

    axes = _sweep_axes(ds)
    if "regime_fraction" in ds:
        cat = next(d for d in ds["regime_fraction"].dims if d not in axes)
        out = [np.asarray(ds[v].transpose(*axes, cat).values, float)
               for v in ("regime_fraction", "regime_fraction_low", "regime_fraction_high")]
        return (*out, _category_names(ds, cat, out[0].shape[-1]))
    if "regime" not in ds or "member" not in ds["regime"].dims:
        raise ValueError("no regime_fraction and no per-member regime in this dataset: not an ensemble sweep")
    from .._analysis.regimes import member_outcomes

    flags = _flags(ds["regime"], _DEFAULT_REGIMES)
    codes, valid = member_outcomes(ds["regime"].transpose(*axes, "member").values,
                                   ds["settled_regime"].transpose(*axes, "member").values
                                   if "settled_regime" in ds else None)
    n_cat = max(flags) + 1
    valid &= codes < n_cat
    frac, low, high, _ = fractions(np.where(valid, codes, 0), n_cat, axis=-1, valid=valid)
    return frac, low, high, [flags.get(i, f"regime {i}") for i in range(n_cat)]


def _category_names(ds, dim: str, n: int) -> list[str]:
    """Regime names along a fraction's category dimension: a string coordinate on it, else the flags."""
    for c in ds.coords:
        if ds[c].dims == (dim,) and np.asarray(ds[c].values).dtype.kind in "OUS":
            return [str(v) for v in ds[c].values]
    if dim in ds.coords and np.asarray(ds[dim].values).dtype.kind in "iu":
        flags = _flags(ds["regime"], _DEFAULT_REGIMES) if "regime" in ds.data_vars else dict(enumerate(_DEFAULT_REGIMES))
        return [flags.get(int(v), f"regime {int(v)}") for v in ds[dim].values]
    return list(_DEFAULT_REGIMES + ("transient", "intermittent"))[:n]


def onset_histogram(onsets: Sequence[float], printed: float | None = None, ax=None) -> Figure:
    """The chaos onset times of an ensemble of orbits (Fig. 5, issue 10) as a histogram, with the
    paper's one-orbit value marked; members that never rise are counted in the title.

    Arguments:
        onsets: onset time per member (s; NaN: no onset).
        printed: the paper's value (s), drawn as a vertical line.
        ax: an axes to draw into (default: a new figure).
    """
    fig, ax = _new_figure(ax, (6.0, 3.6))
    on = np.asarray(onsets, float)
    hit = on[np.isfinite(on)]
    if hit.size:
        lo, hi = float(hit.min()), float(hit.max())
        pad = max(0.5, 0.05 * (hi - lo))
        ax.hist(hit, bins=np.linspace(lo - pad, hi + pad, min(30, max(5, hit.size // 2)) + 1), color="#4c72b0",
                edgecolor="white", label=f"{hit.size} members")
    if printed is not None:
        ax.axvline(printed, color="#c44e52", lw=2, label=f"paper, one orbit ({printed:g} s)")
    ax.set_xlabel("chaos onset time (s)")
    ax.set_ylabel("members")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"Chaos onset over {on.size} orbits from near the origin"
                 + (f" ({on.size - hit.size} never rise)" if on.size > hit.size else ""))
    _legend(ax, None)
    return fig


def fraction_plot(ds, what: str = "regime", ax=None) -> Figure:
    """Fractions of the ensemble versus the sweep's one axis: stacked areas above, each share with its
    Wilson 95 % band below.

    Arguments:
        ds: a 1-D ensemble sweep (``regime_fraction`` or per-member ``regime``; ``attractor_fraction``).
        what: "regime" (shares of the regimes) or "attractor" (shares of the identified attractors).
        ax: unused unless given as a pair ``(top, bottom)`` of axes to draw into.
    """
    axes = _require_axes(ds, 1, "fraction_plot")
    x = np.asarray(ds[axes[0]].values, float)
    if what == "regime":
        frac, low, high, names = _regime_fractions(ds)
        colours = [_regime_colour(n, i) for i, n in enumerate(names)]
        labels = [_regime_label(n) for n in names]
    elif what == "attractor":
        if "attractor_fraction" not in ds:
            raise ValueError("fraction_plot(what='attractor') needs an 'attractor_fraction' variable")
        frac, low, high = (np.asarray(ds[v].transpose(axes[0], "attractor_id").values, float)
                           for v in ("attractor_fraction", "attractor_fraction_low", "attractor_fraction_high"))
        ids = [int(v) for v in ds["attractor_id"].values] if "attractor_id" in ds.coords else list(range(frac.shape[1]))
        reg = _flags(ds["attractor_regime"], _DEFAULT_REGIMES) if "attractor_regime" in ds else {}
        codes = (np.asarray(ds["attractor_regime"].values).astype(int).tolist() if "attractor_regime" in ds
                 else [None] * len(ids))
        labels = [f"#{i}" + (f" ({_regime_label(reg.get(c, str(c)))})" if c is not None else "")
                  for i, c in zip(ids, codes)]
        colours = [_ATTRACTOR_COLOURS[i % len(_ATTRACTOR_COLOURS)] for i in range(len(ids))]
        names = labels
    else:
        raise ValueError(f"what must be 'regime' or 'attractor', got {what!r}")
    present = [i for i in range(frac.shape[1]) if np.nanmax(np.nan_to_num(frac[:, i], nan=0.0)) > 0]
    if ax is None:
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(8.6, 6.4), sharex=True, layout="constrained",
                                          height_ratios=(1.2, 1.0))
    else:
        top, bottom = ax
        fig = top.figure
    f0 = np.nan_to_num(frac[:, present], nan=0.0)
    top.stackplot(x, f0.T, colors=[colours[i] for i in present], labels=[labels[i] for i in present],
                  edgecolor="white", linewidth=0.4)
    top.set_ylim(0, 1)
    top.set_ylabel("share of the members")
    if x.size <= 60:
        top.plot(x, np.full(x.shape, 1.0), linestyle="none", marker="v", markersize=3, color="k", clip_on=False)
    for i in present:
        bottom.fill_between(x, low[:, i], high[:, i], color=colours[i], alpha=0.25, linewidth=0)
        bottom.plot(x, frac[:, i], color=colours[i], marker="o" if x.size <= 60 else None, markersize=2.5,
                    linewidth=1.2)
    bottom.axhline(0.5, color="0.4", linewidth=0.6, linestyle=":")
    bottom.set_ylim(-0.02, 1.02)
    bottom.set_ylabel("share, with its Wilson 95 % interval")
    bottom.set_xlabel(_coord_label(ds, axes[0]))
    top.set_title(_title(ds, f"{'Regime' if what == 'regime' else 'Attractor'} fractions" + _members_text(ds)))
    handles = [Patch(facecolor=colours[i], edgecolor="0.3", linewidth=0.5, label=labels[i]) for i in present]
    handles.append(Line2D([], [], color="0.4", linewidth=0.6, linestyle=":", label="1/2: the verdict threshold"))
    _legend(top, handles, "regime" if what == "regime" else "attractor")
    return fig


def fraction_map(ds, regime: str = "chaotic", ax=None) -> Figure:
    """Map of the share of members in ``regime`` (2-D ensemble sweep); a dot marks each cell whose
    Wilson 95 % interval contains 1/2 (the report's "mixed")."""
    axes = _require_axes(ds, 2, "fraction_map")
    frac, low, high, names = _regime_fractions(ds)
    if regime not in names:
        raise ValueError(f"no regime {regime!r} among {names}")
    i = names.index(regime)
    p, lo, hi = frac[..., i], low[..., i], high[..., i]
    fig, ax = _new_figure(ax, (8.6, 6.0))
    xv, yv = ds[axes[0]].values, ds[axes[1]].values
    xe, ye = _edges(xv), _edges(yv)
    cmap = plt.get_cmap("Reds").with_extremes(bad=NOT_COMPUTED_COLOUR)
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(p).T, cmap=cmap, vmin=0.0, vmax=1.0, shading="flat",
                         rasterized=True)
    fig.colorbar(mesh, ax=ax, label=f"share of members {_regime_label(regime)}")
    mixed = np.isfinite(p) & (lo <= 0.5) & (hi >= 0.5)
    handles = []
    if mixed.any():
        gx, gy = np.meshgrid(xv, yv, indexing="ij")
        ax.plot(gx[mixed], gy[mixed], linestyle="none", marker="o", markersize=3, markerfacecolor="white",
                markeredgecolor="k", markeredgewidth=0.6)
        handles.append(Line2D([], [], linestyle="none", marker="o", markersize=3, markerfacecolor="white",
                              markeredgecolor="k", label="95 % interval contains 1/2"))
    ax.set_xlim(xe.min(), xe.max())
    ax.set_ylim(ye.min(), ye.max())
    ax.set_xlabel(_coord_label(ds, axes[0]))
    ax.set_ylabel(_coord_label(ds, axes[1]))
    ax.set_title(_title(ds, f"Share {_regime_label(regime)}" + _members_text(ds)))
    if handles:
        _legend(ax, handles)
    return fig


def n_attractors_map(ds, ax=None) -> Figure:
    """Map of the number of distinct attractors the members of each point reached (``n_attractors``)."""
    if "n_attractors" not in ds:
        raise ValueError("n_attractors_map needs an 'n_attractors' variable")
    axes = _require_axes(ds, 2, "n_attractors_map")
    n = np.asarray(ds["n_attractors"].transpose(*axes).values, float)
    n = np.where(n < 0, np.nan, n)
    top = int(np.nanmax(n)) if np.isfinite(n).any() else 1
    fig, ax = _new_figure(ax, (8.6, 6.0))
    xe, ye = _edges(ds[axes[0]].values), _edges(ds[axes[1]].values)
    cmap = plt.get_cmap("viridis", top + 1).with_extremes(bad=NOT_COMPUTED_COLOUR)
    norm = BoundaryNorm(np.arange(top + 2) - 0.5, top + 1)
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(n).T, cmap=cmap, norm=norm, shading="flat", rasterized=True)
    cb = fig.colorbar(mesh, ax=ax, label="attractors found")
    cb.set_ticks(np.arange(top + 1))
    ax.set_xlabel(_coord_label(ds, axes[0]))
    ax.set_ylabel(_coord_label(ds, axes[1]))
    m = ds.sizes.get("member")
    ax.set_title(_title(ds, "Number of attractors" + (f" ({m} members per point)" if m else "")))
    return fig


def is_case_axis(values: Sequence[float], most: int = 8) -> bool:
    """A few unevenly spaced values (e.g. the gains k = 4, 7, 10, 14, 18, 22): cases to compare, not a
    continuum to draw as a plane (whose cell widths would mean nothing)."""
    v = np.asarray(values, float)
    if v.size < 2 or v.size > most:
        return False
    d = np.diff(v)
    return not np.allclose(d, d[0], rtol=1e-6)


def outcome_points(ds, along: str, ax=None) -> Figure:
    """Each outcome's share of the members against one axis, pooled over the other axes: points with their
    Wilson 95 % intervals, one series per outcome (the known equilibrium a member reached, else its regime).
    A member's runs at the pooled points count as one cluster (Kish's effective size, as the report does).

    Arguments:
        ds: an ensemble sweep (per-member ``regime``; ``settled_regime`` and ``equilibrium`` where stored).
        along: the axis the shares are drawn against; the members at every value of the other axes pool.
        ax: a matplotlib axes to draw into (default: a new figure).
    """
    from .._analysis.regimes import member_outcomes
    from .._analysis.stats import effective_size, wilson

    axes = _sweep_axes(ds)
    if along not in axes:
        raise ValueError(f"outcome_points: {along!r} is not an axis of this file ({axes})")
    if "regime" not in ds or "member" not in ds["regime"].dims:
        raise ValueError("outcome_points needs per-member regimes (an ensemble sweep)")
    order = [along] + [a for a in axes if a != along] + ["member"]
    reg = np.asarray(ds["regime"].transpose(*order).values)
    settled = np.asarray(ds["settled_regime"].transpose(*order).values) if "settled_regime" in ds else None
    codes, counted = member_outcomes(reg, settled)
    names = {c: _regime_label(n) for c, n in _flags(ds["regime"], _DEFAULT_REGIMES).items()}
    labels = np.array([names.get(int(c), str(int(c))) for c in codes.ravel()], dtype=object).reshape(codes.shape)
    if "equilibrium" in ds:
        eq = np.asarray(ds["equilibrium"].transpose(*order).values)
        eq_names = _flags(ds["equilibrium"], ())
        hit = counted & (eq >= 0)
        import re

        # Equilibria named per case ("k10_S1": the second stable equilibrium found at k = 10) read as one
        # series per role across the cases ("at S1 (of each k)").
        per_case = re.compile(rf"^{re.escape(along)}[-+0-9.eE]+_(.+)$")

        def eq_label(e):
            name = str(eq_names.get(int(e), e))
            m = per_case.match(name)
            return f"at {m.group(1)} (of each {along})" if m else f"at {name}"

        labels = np.where(hit, np.vectorize(eq_label, otypes=[object])(eq), labels)
    n_x, n_m = labels.shape[0], labels.shape[-1]
    lab = labels.reshape(n_x, -1)
    ok = counted.reshape(n_x, -1)
    kinds = sorted({str(x) for x in lab[ok]})
    x = np.asarray(ds[along].values, float)
    fig, ax = _new_figure(ax, (8.6, 5.0))
    width = 0.6 * (np.min(np.diff(np.sort(x))) if x.size > 1 else 1.0)
    eq_palette, n_eq = _ATTRACTOR_COLOURS[1:] + _EXTRA_COLOURS, 0
    for i, kind in enumerate(kinds):
        k = np.array([np.sum(lab[j][ok[j]] == kind) for j in range(n_x)])
        n = ok.sum(axis=1)
        share = np.where(n > 0, k / np.maximum(n, 1), np.nan)
        # A member's runs at the pooled points are one cluster (they share its state): Kish's effective size.
        n_eff = np.array([effective_size((lab[j] == kind).reshape(-1, n_m), ok[j].reshape(-1, n_m))
                          for j in range(n_x)])
        lo, hi = wilson(np.nan_to_num(share) * n_eff, n_eff)
        dx = (i - (len(kinds) - 1) / 2) * width / max(len(kinds), 1)
        # A regime in its colour of every map (the palette's teal had drawn "unbounded" as "at S1"); the
        # equilibria from the attractor palette without its first blue, the sink's.
        if kind in REGIME_COLOURS:
            colour = REGIME_COLOURS[kind]
        else:
            colour = eq_palette[n_eq % len(eq_palette)]
            n_eq += 1
        # An outcome seen at one case only is drawn there alone: its zeros elsewhere say nothing.
        show = (k > 0) | (np.count_nonzero(k) >= 2)
        ax.errorbar((x + dx)[show], share[show], yerr=[(share - lo)[show], (hi - share)[show]], fmt="o",
                    color=colour, markersize=5, capsize=3, linewidth=1.1, label=kind)
    ax.axhline(0.5, color="0.4", linewidth=0.6, linestyle=":")
    ax.set_xticks(x)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(_coord_label(ds, along))
    pooled = [a for a in axes if a != along]
    ax.set_ylabel("share of the members, with its Wilson 95 % interval")
    ax.set_title(_title(ds, "Outcomes" + _members_text(ds)
                        + (f" and every {', '.join(pooled)}" if pooled else "")))
    handles = ax.get_legend_handles_labels()[0]
    handles.append(Line2D([], [], color="0.4", linewidth=0.6, linestyle=":", label="1/2"))
    _legend(ax, handles, "outcome")
    return fig
