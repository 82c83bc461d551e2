"""A finished map's periodic, quasi-periodic and undetermined points re-decided by the Floquet multipliers of the cycle at each orbit's end.

:func:`refloquet_file` reads a sweep file (its ``final_state``, ``regime`` and,
where stored, ``regime_evidence``), rebuilds each point's parameters as the
sweep did (``HeliParams(**config["params"] | swept values)``) and runs the
per-point kernel :func:`helijax._bifurcation.floquet.floquet_outputs` on them
(the rule: that module's docstring). The file is not changed: the result is a
new ``xarray.Dataset`` over the file's grid, written to a new file if asked.
It sits here, above the store, because the bifurcation layer may not read
files; once the sweep calls the kernel per tile, a map gets these outputs
directly and this is the way to add them to maps written before.

:func:`helijax._report.bifurcation.region_border` measures how well a curve
bounds a region of a map: the share of the region's border cells within one
grid cell of the curve, as :func:`helijax._report.bifurcation.border_agreement`
does for the sink region and E1's fold curves.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from .._analysis.regimes import Regime
from .._analysis.stats import wilson
from .._bifurcation.floquet import OUTPUTS, floquet_outputs
from .._bifurcation.shooting import CycleError, CycleStatus
from .._model import STATE_NAMES, HeliParams, batch_axes, vector_field
from .._store import load, stored_config


def refloquet_file(path: str | os.PathLike, out: str | os.PathLike | None = None, *, evidence_end: bool = True,
                   **kernel: Any):
    """The Floquet outputs of a sweep file's periodic, quasi-periodic and undetermined points, as a Dataset.

    Arguments:
        path: a helijax sweep file with ``final_state`` and ``regime`` (a helicopter sweep: ``HeliParams``).
        out: where to write the Dataset (a new HDF5/netCDF file; never ``path``); None: not written.
        evidence_end: in a file with the evidence outputs, start from where the evidence window leaves each
            orbit, as the sweep output ``floquet`` does (the window is run again from the final states);
            False: from the final states.
        kernel: settings of :func:`floquet_outputs` (``steps``, ``h_max``, ``return_time``, ``chunk``,
            ``tol``, ...); ``h_max`` defaults to the sweep's ``dt``.

    Returns an ``xarray.Dataset`` over the file's dimensions with ``regime_before``, the
    outputs of :data:`helijax._bifurcation.floquet.OUTPUTS` (``regime`` re-decided),
    ``floquet_verdict`` and the attribute ``floquet_wall_s``.
    """
    import xarray as xr

    path = os.fspath(path)
    cfg = stored_config(path)
    if cfg is None or "axis_order" not in cfg:
        raise CycleError(f"{path} is not a helijax sweep file")
    if out is not None and os.path.abspath(os.fspath(out)) == os.path.abspath(path):
        raise CycleError("out must be a new file, not the sweep file itself")
    ds = load(path)
    for v in ("final_state", "regime"):
        if v not in ds:
            raise CycleError(f"{path} has no {v!r} variable: rerun the sweep with outputs including {v!r}")
    dims = [d for d in ds["regime"].dims]
    reg = ds["regime"].transpose(*dims).values
    shape = reg.shape
    fs = ds["final_state"].transpose(*dims, "state").values.reshape(-1, ds.sizes["state"])
    ev = ds["regime_evidence"].transpose(*dims).values.ravel() if "regime_evidence" in ds else None
    grid = np.meshgrid(*[ds[d].values if d in ds.coords else np.arange(ds.sizes[d]) for d in dims], indexing="ij")
    swept = {d: g.ravel() for d, g in zip(dims, grid) if d in cfg["axes"] and d not in STATE_NAMES}
    p = HeliParams(**{**cfg["params"], **swept})
    kernel.setdefault("h_max", float(cfg["dt"]))
    t0 = time.perf_counter()
    t_ev = 0.0
    if evidence_end and ev is not None:
        # The sweep's Floquet step starts where the evidence window left each orbit (up to its budget of
        # windows later where it was still converging); a file written before it has only the final states:
        # the window is run again from them (the same window, so the same end states).
        from .._analysis.evidence import EvidenceSpec, evidence_batch, observable_index
        from .._bifurcation.floquet import EXAMINED

        need = np.flatnonzero(np.isin(reg.ravel(), [int(r) for r in EXAMINED]) & (ev > 0)
                              & np.all(np.isfinite(fs), axis=1))
        if need.size:
            es = EvidenceSpec(observable=observable_index(cfg.get("evidence_observable"), STATE_NAMES),
                              budget=float(cfg.get("evidence_budget", 4.0)))
            r = evidence_batch(vector_field, fs, p, np.full(len(fs), float(cfg["t_transient"] + cfg["t_measure"])),
                               float(cfg["dt"]), float(cfg["t_measure"]), es, in_axes=batch_axes(p), lanes=need,
                               backend=cfg.get("backend", "auto"))
            end = r["state_end"]
            fs = np.where(np.all(np.isfinite(end), axis=1)[:, None], end, fs)
        t_ev = time.perf_counter() - t0
    if "frequency" in ds and "period_hint" not in kernel:  # the evidence's strongest line, where no return is found
        with np.errstate(divide="ignore", invalid="ignore"):
            kernel["period_hint"] = 1.0 / ds["frequency"].transpose(*dims, "peak").values.reshape(-1, ds.sizes["peak"])[:, 0]
    o = floquet_outputs(vector_field, fs, p, reg.ravel(), in_axes=batch_axes(p),
                        evidence=None if ev is None else np.where(ev < 0, 0, ev), **kernel)
    wall = time.perf_counter() - t0
    coords = {d: ds[d] for d in dims if d in ds.coords}
    data = {"regime_before": (dims, reg.astype(np.int8), {"long_name": "the file's regime",
                                                          **Regime.flag_attrs()})}
    for k, (units, long_name) in OUTPUTS.items():
        attrs = {"units": units, "long_name": long_name}
        if k == "regime":
            attrs.update(Regime.flag_attrs())
        if k == "floquet_status":
            attrs.update(CycleStatus.flag_attrs())
        data[k] = (dims, o[k].reshape(shape), attrs)
    data["floquet_verdict"] = (dims, o["floquet_verdict"].reshape(shape), {
        "long_name": "what the multipliers say", "flag_values": [0, 1, 2, 3, 4],
        "flag_meanings": "no_cycle attracting complex_unstable real_unstable marginal"})
    res = xr.Dataset(data, coords=coords, attrs={"source": path, "floquet_wall_s": wall, "evidence_rerun_s": t_ev,
                                                 "rule": "helijax._bifurcation.floquet"})
    if out is not None:
        res.to_netcdf(os.fspath(out), engine="h5netcdf", invalid_netcdf=True)
    return res


def regime_counts(before: np.ndarray, after: np.ndarray, examined: np.ndarray) -> dict[str, Any]:
    """Counts of the examined points by regime, before and after, with Wilson 95 % intervals of the shares."""
    out: dict[str, Any] = {"n": int(examined.sum())}
    n = int(examined.sum())
    for label, codes in (("before", before), ("after", after)):
        rows = {}
        for r in Regime:
            c = int(np.sum(examined & (codes == r)))
            if c:
                lo, hi = wilson(c, n)
                rows[r.name.lower()] = {"count": c, "share": c / n, "wilson95": [float(lo), float(hi)]}
        out[label] = rows
    return out


#: The verdict rule of the quasi-periodic (green) region by the multipliers: it is quasi-periodic if most of
#: the points its exponents call quasi-periodic keep the label (no attracting cycle found, two base frequencies):
#: the Wilson 95 % interval of that share lies above 1/2 (agrees), below it (differs), or straddles it.
MAJORITY = 0.5


def floquet_counts(ds) -> dict[str, Any]:
    """The re-decided counts of a map that carries the Floquet output (``regime_exponents`` and ``floquet_*``).

    ``green``: the points the exponents call quasi-periodic (the paper's green region), by their regime after
    the evidence and the multipliers; ``qu``: the points the evidence left quasi-periodic or undetermined
    (the ones the multipliers are there to decide), before and after (:func:`regime_counts`); ``why``: what
    the search found at the ``qu`` points left undetermined (CycleStatus names, or the verdict).
    """
    from .evidence import evidence_label

    before = np.asarray(evidence_label(ds))
    after = np.asarray(ds.regime.values)
    rexp = np.asarray(ds.regime_exponents.values)
    st = np.asarray(ds.floquet_status.values)
    verdict = np.asarray(ds.floquet_verdict.values)
    qu = np.isin(before, [Regime.QUASI_PERIODIC, Regime.UNDETERMINED])
    green = rexp == Regime.QUASI_PERIODIC
    left = qu & (after == Regime.UNDETERMINED)
    from .._bifurcation.floquet import VERDICTS

    why: dict[str, int] = {}
    for v, s in zip(verdict[left], st[left]):
        k = VERDICTS[int(v)] if v > 0 else (CycleStatus.describe(s) if s >= 0 else "not_examined")
        why[k] = why.get(k, 0) + 1
    found = (verdict == 1) & qu
    conv = np.asarray(ds.cycle_convergence_time.values)[found]
    return {"green": regime_counts(rexp, after, green), "qu": regime_counts(before, after, qu), "why": why,
            "convergence_time_median": float(np.median(conv)) if conv.size else float("nan"),
            "periodic_found": int(found.sum())}


def add_floquet_rows(ctx, row_cls, ds, settings: str) -> None:
    """The report rows of this run's Fig. 6c map from its own Floquet output (none for a map without it)."""
    if "floquet_status" not in ds or "regime_exponents" not in ds:
        return
    c = floquet_counts(ds)
    g, q = c["green"], c["qu"]

    def share(block, name):
        v = block["after"].get(name)
        if v is None:
            return f"0 (0 % [0, {100 * wilson(0, max(block['n'], 1))[1]:.0f}])"
        return f"{v['count']} ({100 * v['share']:.0f} % [{100 * v['wilson95'][0]:.0f}, {100 * v['wilson95'][1]:.0f}])"
    rule = ("the rule (helijax._bifurcation.floquet): an attracting cycle found at the orbit (every nontrivial "
            "|mu| < 1 by more than the error margin) makes the point periodic, however slowly it attracts; "
            "quasi_periodic stays only where no attracting cycle is found and the evidence shows two base "
            "frequencies; shares with Wilson 95 % intervals")
    if g["n"]:
        qp = g["after"].get("quasi_periodic", {"count": 0})["count"]
        lo, hi = (float(v) for v in wilson(qp, g["n"]))
        verdict = "agrees" if lo > MAJORITY else "differs" if hi < MAJORITY else "unresolved"
        ctx.rows.append(row_cls(
            claim="Fig. 6c map: the quasi-periodic (green) region, by the Floquet multipliers",
            paper="quasi-periodic (L1 = L2 = 0)",
            helijax=(f"of {g['n']} points labelled quasi-periodic by L1 = L2 = 0: periodic (an attracting cycle) "
                     f"{share(g, 'periodic')}, quasi-periodic {share(g, 'quasi_periodic')}, undetermined "
                     f"{share(g, 'undetermined')}"
                     + "".join(f", {k} {v['count']}" for k, v in g["after"].items()
                               if k not in ("periodic", "quasi_periodic", "undetermined"))),
            settings=settings, verdict=verdict,
            reason=rule + f"; verdict: the quasi-periodic share's interval against {MAJORITY:g}"))
    if q["n"]:
        und = q["after"].get("undetermined", {"count": 0})["count"]
        lo, hi = (float(v) for v in wilson(und, q["n"]))
        why = ", ".join(f"{k} {v}" for k, v in sorted(c["why"].items(), key=lambda kv: -kv[1]))
        ctx.rows.append(row_cls(
            claim="Fig. 6c map: its quasi-periodic and undetermined points decided by the multipliers",
            paper="(not in the paper; issue 22's target: at most 10 % stay undetermined)",
            helijax=(f"of {q['n']} points the exponents and evidence left quasi-periodic or undetermined: periodic "
                     f"{share(q, 'periodic')}, quasi-periodic {share(q, 'quasi_periodic')}, undetermined "
                     f"{share(q, 'undetermined')}; median convergence time -T/ln|mu| of the cycles found "
                     f"{c['convergence_time_median']:.0f} s" + (f"; the undetermined: {why}" if why else "")),
            settings=settings, verdict="agrees" if hi <= 0.10 else "differs" if lo > 0.10 else "unresolved",
            reason=rule + "; verdict: the undetermined share's interval against 10 %"))
    ctx.sections.append(("Fig. 6c: the quasi-periodic region by the Floquet multipliers", (
        f"A cycle was searched for at the end of every periodic, quasi-periodic and undetermined orbit of this "
        f"run's map (Newton shooting from where the evidence window left the orbit; the sweep output `floquet`). "
        f"{c['periodic_found']} of the {q['n']} quasi-periodic or undetermined points have an attracting cycle: "
        "their orbits approach it so slowly (a complex pair of multipliers just inside the unit circle) that "
        "their beat looked like a second base frequency. See the regime rules in the docs."), []))
