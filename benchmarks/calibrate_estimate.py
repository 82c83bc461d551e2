"""The announced time's tables (``helijax._report.jobs``) from quiet reproduction runs' ``timings.json`` (issue 27).

A non-adaptive run (``HELIJAX_NO_ADAPTIVE=1``) gives each job's reference seconds at its point-steps
(``JOB_SECONDS``): its seconds in the native kernels scaled to ``REFERENCE_RATE`` by the rate its probe measured,
the rest as they were, and that split as each job's ``KERNEL_SHARE``; an adaptive run of the same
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
    r, R = base["rate_point_steps_per_s"], J.REFERENCE_RATE
    scale = r / R

    def reference(wall, kernel):
        """Seconds on the reference machine: the kernels' by the probes' ratio, the rest as they were (a run
        without kernel_s, from before it was recorded: all of it by the ratio)."""
        return wall * scale if kernel is None else kernel * scale + (wall - kernel)

    def share(wall, kernel):
        ref = reference(wall, kernel)
        return round(kernel * scale / ref, 3) if kernel is not None and ref > 0 else None

    table = {s: (round(reference(j["wall_s"], j.get("kernel_s")), 1), j["point_steps"]) for s, j in base["jobs"].items()}
    print(f"# {mode}: JOB_SECONDS[{mode!r}] (at REFERENCE_RATE = {J.REFERENCE_RATE:g}; this run's probe "
          f"{base['rate_point_steps_per_s']:.3g}/s)")
    print(json.dumps(table))
    cyc = base.get("cycles_s") or 0.0
    inp = base.get("analysis_inputs_s") or 0.0
    print(f"ANALYSIS_SECONDS[{mode!r}] = {reference(base['analysis_s'], base.get('analysis_kernel_s')):.0f}; "
          f"SPEC_SECONDS[{mode!r}] = {base['specs_s']:.0f}; "
          f"CYCLE_SECONDS[{mode!r}] = {reference(cyc, base.get('cycles_kernel_s')):.0f}; "
          f"INPUT_SECONDS[{mode!r}] = {reference(inp, base.get('analysis_inputs_kernel_s')):.0f}")
    if all(j.get("kernel_s") is not None for j in base["jobs"].values()):
        ks = {s: share(j["wall_s"], j["kernel_s"]) for s, j in base["jobs"].items()}
        ks["analysis"] = share(base["analysis_s"], base.get("analysis_kernel_s"))
        ks["cycles"] = share(cyc, base.get("cycles_kernel_s"))
        if inp:
            ks["inputs"] = share(inp, base.get("analysis_inputs_kernel_s"))
        print(f"KERNEL_SHARE[{mode!r}] = {json.dumps(ks)}")
    beside = set(base.get("beside", ()))
    sweeps = sum(j["wall_s"] for s, j in base["jobs"].items() if s not in beside)
    side = sum(j["wall_s"] for s, j in base["jobs"].items() if s in beside) + cyc + inp
    print(f"this run: the sweeps {sweeps:.0f} s, beside them {side:.0f} s (jobs, the cycles' curves and the analysis's inputs), "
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
