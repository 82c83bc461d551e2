"""The evidence behind the paper's quasi-periodic claims (issue 15), as rows of ``helijax reproduce``'s report.

The paper calls Fig. 6c's green region quasi-periodic from the exponents
alone (L1 = L2 = 0 within the zero band). The band cannot tell a 2-torus
from a cycle that attracts slowly, nor from an orbit still converging; the
evidence window (:mod:`helijax._analysis.evidence`) can. The reproduction's
own Fig. 6c map carries the evidence (it is on by default): the rows count,
among the map's points whose exponents say quasi-periodic, what the evidence
made of them (:func:`summarise_map`), computed by the run.
``benchmarks/evidence_fig6c.py`` re-measures the 200 x 200 map the same way
(:func:`summarise` of its JSON rows).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from .._analysis.stats import wilson

#: What the re-measure's points became: category -> points (see :func:`summarise`).
CATEGORIES = ("torus", "periodic", "converging", "conflict", "sink", "chaotic", "failed")

#: Verdict rule: the green region is quasi-periodic if most of its points are tori: the Wilson 95 %
#: interval of the tori's share lies above 1/2 (agrees), below it (differs), or straddles it (unresolved).
MAJORITY = 0.5


#: The re-measure's sampling step (s): 31 RK4 steps of 2 ms (``EvidenceSpec.sample_steps(500, 2e-3)``).
SAMPLE_DT = 0.062


def evidence_label(ds):
    """The regime of each point as the evidence decided it: ``regime`` itself, or, in a map that carries the
    Floquet output (which re-decides ``regime``), the exponents' label refined by the stored evidence."""
    import numpy as np

    from .._analysis.regimes import refine_regime

    if "regime_exponents" not in ds:
        return ds.regime.values
    return refine_regime(ds.regime_exponents.values, np.maximum(ds.regime_evidence.values, 0))[0]


def summarise_map(ds) -> dict[str, int]:
    """:func:`summarise`'s counts for a map file that carries the evidence: among its points whose exponents say
    quasi-periodic (L1 and L2 in the zero band, the orbit bounded), what the evidence made of each."""
    from .._analysis.evidence import EvidenceFlag, EvidenceSpec
    from .._analysis.regimes import Regime, zero_band
    import json

    import numpy as np

    cfg = json.loads(ds.attrs["config_json"])
    lam, se = ds.lyapunov.values[..., :2], ds.lyapunov_stderr.values[..., :2]
    reg, flags = evidence_label(ds), ds.regime_evidence.values.astype(int)
    band = np.asarray(zero_band(se, float(cfg["t_measure"])))
    examined = (flags & int(EvidenceFlag.EXAMINED)) > 0
    qp = examined & np.all(np.abs(lam) <= band, axis=-1)
    inherited = 0
    if "computed" in ds:  # an adaptive map (issue 27): an inherited point is a copy of its block's corner, not a run
        inherited = int(np.sum(qp & (ds.computed.values == 0)))
        qp &= ds.computed.values > 0
    category = {int(Regime.QUASI_PERIODIC): "torus", int(Regime.PERIODIC): "periodic", int(Regime.SINK): "sink",
                int(Regime.CHAOTIC): "chaotic"}
    out = dict.fromkeys(("points", *CATEGORIES, "aliased"), 0)
    spec = EvidenceSpec(budget=float(cfg.get("evidence_budget", 4.0)))
    sample_dt = spec.sample_steps(float(cfg["t_measure"]), float(cfg["dt"])) * float(cfg["dt"])
    f1 = ds.frequency.values[..., 0]
    for r, fl, f in zip(reg[qp], flags[qp], f1[qp]):
        out["points"] += 1
        if int(r) == Regime.UNDETERMINED:
            out["converging" if fl & int(EvidenceFlag.CONVERGING) else "conflict"] += 1
        else:
            out[category.get(int(r), "failed")] += 1
        out["aliased"] += bool(np.isfinite(f) and f >= 0.25 / sample_dt)
    if inherited:
        out["inherited"] = inherited
    return out


def summarise(rows: Iterable[Mapping[str, Any]], sample_dt: float = SAMPLE_DT) -> dict[str, int]:
    """Counts per category of re-measured points (rows of ``benchmarks/evidence_fig6c.py``'s JSON).

    ``torus``: labelled quasi_periodic with the evidence (two base frequencies);
    ``periodic``: one base frequency, settled; ``converging`` / ``conflict``:
    undetermined, still converging after the budget / the evidence conflicts;
    ``sink``, ``chaotic``; ``failed``: run away or diverged on the rerun.
    ``aliased`` counts the points whose strongest line lies above a quarter of
    the sampling rate (no structure claimed), whatever their category.
    """
    out = dict.fromkeys(("points", *CATEGORIES, "aliased"), 0)
    for r in rows:
        out["points"] += 1
        ev, flags = r["evidence"], r["flags"]
        if ev == "quasi_periodic":
            out["torus"] += 1
        elif ev == "undetermined":
            out["converging" if "converging" in flags else "conflict"] += 1
        elif ev in ("periodic", "sink", "chaotic"):
            out[ev] += 1
        else:
            out["failed"] += 1
        f = r.get("frequency_hz") or []
        if f and f[0] >= 0.25 / sample_dt:
            out["aliased"] += 1
    return out


def quasi_periodic_rows(summary: Mapping[str, int], row_cls, settings: str) -> list:
    """The report rows of the Fig. 6c quasi-periodic region from a re-measure's counts."""
    n = summary["points"]
    k = summary["torus"]
    lo, hi = (float(v) for v in wilson(k, n))
    verdict = "agrees" if lo > MAJORITY else "differs" if hi < MAJORITY else "unresolved"
    share = lambda c: f"{summary[c]} ({100 * summary[c] / n:.0f} %)"  # noqa: E731
    got = (f"of {n} points labelled quasi-periodic by L1 = L2 = 0: tori (two base frequencies) "
           f"{k}, p = {k / n:.2f} [{lo:.2f}, {hi:.2f}]; slowly attracting cycles (one base frequency) "
           f"{share('periodic')}; undetermined {summary['converging'] + summary['conflict']} "
           f"(still converging {summary['converging']}, conflicting evidence {summary['conflict']}); "
           f"sink {summary['sink']}, chaotic {summary['chaotic']}, other fate on the rerun {summary['failed']}")
    reason = ("the exponents' zero band cannot tell a torus from a slowly attracting cycle; "
              f"only the tori are quasi-periodic by the evidence (rule: Wilson 95 % interval of their share "
              f"against 1/2); {summary['aliased']} points have their strongest line above a quarter of the "
              "sampling rate, where no structure is claimed")
    if summary.get("inherited"):
        reason += (f"; an adaptive map: its {summary['inherited']} inherited quasi-periodic points are copies of "
                   "their blocks' corners, not runs, and are not counted")
    return [row_cls(claim="Fig. 6c map: the quasi-periodic (green) region, by the evidence of its orbits",
                    paper="quasi-periodic (L1 = L2 = 0)", helijax=got,
                    settings=settings,
                    verdict=verdict, reason=reason)]


def add_evidence_rows(ctx, row_cls, ds, settings: str) -> None:
    """Append the evidence rows of this run's Fig. 6c map ``ds`` to a report context (the ``helijax reproduce`` hook)."""
    if "regime_evidence" not in ds:  # a map written without the evidence (a reused old file): no rows
        return
    summary = summarise_map(ds)
    if summary["points"] == 0:
        return
    ctx.rows.extend(quasi_periodic_rows(summary, row_cls, settings))
    n, k = summary["points"], summary["torus"]
    ctx.sections.append(("Fig. 6c: what the quasi-periodic region is (regime evidence)",
                         f"Of the {n} points of this run's map labelled quasi-periodic by their exponents, "
                         f"{k} show two base frequencies (tori), {summary['periodic']} one (slowly attracting "
                         f"cycles), and {summary['converging'] + summary['conflict']} cannot be decided from the "
                         "evidence budget (see the regime evidence in the docs). "
                         "`benchmarks/evidence_fig6c.py` does the same at 200 x 200.", []))
