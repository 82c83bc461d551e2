"""The announced time's tables (``helijax._report.jobs``) from quiet reproduction runs' ``timings.json`` (issue 27).

A non-adaptive run (``HELIJAX_NO_ADAPTIVE=1``) gives each job's reference seconds at its point-steps
(``JOB_SECONDS``), scaled to ``REFERENCE_RATE`` by the rate its probe measured; an adaptive run of the same
mode gives the share of that time each adaptive job took (``ADAPTIVE_WORK``); both give the analysis and
the seconds before the first job. Prints the tables to paste, and each run's estimate against its time.

    python benchmarks/calibrate_estimate.py BASE/timings.json [ADAPTIVE/timings.json]
"""

from __future__ import annotations

import json
import sys

from helijax._report import jobs as J


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        raise SystemExit(__doc__)
    runs = [json.load(open(p)) for p in argv]
    base = runs[0]
    mode = base["mode"]
    scale = base["rate_point_steps_per_s"] / J.REFERENCE_RATE
    table = {s: (round(j["wall_s"] * scale, 1), j["point_steps"]) for s, j in base["jobs"].items()}
    print(f"# {mode}: JOB_SECONDS[{mode!r}] (at REFERENCE_RATE = {J.REFERENCE_RATE:g}; this run's probe "
          f"{base['rate_point_steps_per_s']:.3g}/s)")
    print(json.dumps(table))
    print(f"ANALYSIS_SECONDS[{mode!r}] = {base['analysis_s'] * scale:.0f}; SPEC_SECONDS[{mode!r}] = "
          f"{base['specs_s']:.0f}; CYCLE_SECONDS[{mode!r}] = {(base.get('cycles_s') or 0.0) * scale:.0f}")
    beside = set(base.get("beside", ()))
    sweeps = sum(j["wall_s"] for s, j in base["jobs"].items() if s not in beside)
    side = sum(j["wall_s"] for s, j in base["jobs"].items() if s in beside) + (base.get("cycles_s") or 0.0)
    print(f"this run: the sweeps {sweeps:.0f} s, beside them {side:.0f} s (jobs and the cycles' curves), "
          f"the analysis {base['analysis_s']:.0f} s, before the first job {base['specs_s']:.0f} s")
    if len(runs) > 1:
        ad = runs[1]
        s2 = ad["rate_point_steps_per_s"] / J.REFERENCE_RATE
        shares = {s: round(j["wall_s"] * s2 / (base["jobs"][s]["wall_s"] * scale), 3)
                  for s, j in ad["jobs"].items() if j.get("adaptive_share_assumed", 1.0) != 1.0}
        print(f"ADAPTIVE_WORK[{mode!r}] = {json.dumps(shares)}")
    for r in runs:
        print(f"{r['mode']}: announced {r['estimate_s']:.0f} s, measured {r['measured_s']:.0f} s "
              f"({100 * (r['estimate_s'] / r['measured_s'] - 1):+.0f} %), load {r['load_average']:.1f}")


if __name__ == "__main__":
    main()
