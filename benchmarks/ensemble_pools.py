"""Adaptive ensembles (issue 27) of the report's 1-D and control jobs: sequential against fixed, row by row.

For each of ``fig6a_fractions``, ``fig6b_fractions`` and ``fig7_control_probability``, at the
quick and/or full resolution, builds the job's spec as ``helijax reproduce`` does
(``build_specs(mode, scripts=[...])``: with its ``ADAPTIVE`` entry, and with
``HELIJAX_NO_ADAPTIVE=1`` the fixed spec), runs both in this process one after the other
(``helijax.run_spec``), then computes the report's rows from both files with the report's own
functions (``window_fraction_rows``, ``control_fraction_rows``) and compares every row's verdict
and value. Records members integrated, wall and CPU seconds of both, whether the sequential run's
members are the fixed run's orbits bit for bit, and the machine's load.

    python benchmarks/ensemble_pools.py [--modes quick full] [--jobs fig6a_fractions ...] [--json out.json]
    python benchmarks/ensemble_pools.py --replay DIR/data --modes full --json out.json

``--replay`` integrates nothing: it computes the sequential file from a fixed run's file (the plan
fed with the fixed members' outcomes) and compares the rows the same way.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

import helijax as hj
from _common import cpu_model, finish

JOBS = ("fig6a_fractions", "fig6b_fractions", "fig7_control_probability")


def load_avg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def specs(mode: str, job: str):
    from helijax._report.jobs import build_specs

    old = os.environ.pop("HELIJAX_NO_ADAPTIVE", None)
    try:
        seq = build_specs(mode, scripts=[f"{job}.py"])[f"{job}.py"]
        os.environ["HELIJAX_NO_ADAPTIVE"] = "1"
        fixed = build_specs(mode, scripts=[f"{job}.py"])[f"{job}.py"]
    finally:
        os.environ.pop("HELIJAX_NO_ADAPTIVE", None)
        if old is not None:
            os.environ["HELIJAX_NO_ADAPTIVE"] = old
    assert fixed.adaptive is None and seq.adaptive is not None
    return fixed, seq


def rows_of(job: str, path: str) -> tuple[list, list[str]]:
    from helijax import _paper as paper
    from helijax._equilibria import find_equilibria
    from helijax._model import HeliParams
    from helijax._report.ensembles import WINDOW_CLAIMS, control_fraction_rows, window_fraction_rows

    ds = hj.load(path)
    if job in WINDOW_CLAIMS:
        claim_sets, label = WINDOW_CLAIMS[job]
        return list(window_fraction_rows(ds, claim_sets, label).values()), []
    e3 = find_equilibria(HeliParams(**paper.SEC34, k=18.0, beta=paper.CONTROL_BETA), t=float("inf"))
    e3 = np.asarray(e3.states[e3.nearest(np.asarray(paper.E3))])
    return control_fraction_rows(ds, e3)


def run(spec, out: str) -> dict:
    t, c, load0 = time.perf_counter(), time.process_time(), load_avg()
    hj.run_spec(spec, out, progress=False)
    return {"wall_s": round(time.perf_counter() - t, 2), "cpu_s": round(time.process_time() - c, 2),
            "load_before": load0, "load_after": load_avg()}


def replay(path: str, job: str, mode: str):
    """The sequential run's file computed from a fixed run's file: the plan fed with the fixed ensemble's own
    outcomes (the sequential members are the fixed ensemble's first ones, bit for bit, as the runs above
    check), members not run set to the fill, the plan's datasets and attributes added. No orbit integrated."""
    import json

    from helijax._report.jobs import ADAPTIVE
    from helijax._sweep.refinement import refinement_from
    from helijax._sweep.rounds import EnsemblePlan

    ds = hj.load(path)
    seq = refinement_from(ADAPTIVE[f"{job}.py"][mode])
    dims = [d for d in ds.regime.dims if d != "member"]
    values = [ds[d].values for d in dims]
    shape, M = tuple(len(v) for v in values), ds.sizes["member"]
    out = {v: ds[v].transpose(*dims, "member").values.reshape(-1) for v in ("regime", "settled_regime") if v in ds}
    plan = EnsemblePlan(seq, shape, M, values=values)
    while (f := plan.next_round()) is not None:
        plan.take(f, {k: v[f] for k, v in out.items()})
    run = plan.computed.reshape(*shape, M)
    q = ds.copy(deep=True)
    for v in out:
        a = q[v].transpose(*dims, "member").values.copy()
        a[~run] = -1
        q[v] = (tuple(dims) + ("member",), a)
    cfg = json.loads(q.attrs["config_json"])
    cfg["adaptive"] = seq.to_dict()
    datasets, _, attrs = plan.derived(tuple(dims))
    q.attrs.update(attrs)
    q.attrs["config_json"] = json.dumps(cfg)
    for k, (d, a, _) in datasets.items():
        q[k] = (d, a)
    return q, int(plan.used.sum()), int(np.prod(shape)) * M


def main_replay(directory: str, mode: str, jobs, path: str | None) -> dict:
    results = []
    for job in jobs:
        p = os.path.join(directory, f"{job}.h5")
        q, used, total = replay(p, job, mode)
        rows_f, table_f = rows_of(job, p)
        load = hj.load
        hj.load = lambda _p, q=q: q  # rows_of reads the replayed file
        try:
            rows_s, table_s = rows_of(job, p)
        finally:
            hj.load = load
        cmp = [{"claim": x.claim, "fixed_verdict": x.verdict, "sequential_verdict": y.verdict,
                "equal": x.verdict == y.verdict, "fixed_value": x.helijax, "sequential_value": y.helijax}
               for x, y in zip(rows_f, rows_s)]
        results.append({"mode": mode, "job": job, "file": p, "members": {"fixed": total, "sequential": used},
                        "members_share": round(used / total, 4), "rows": cmp, "outcome_table_fixed": table_f,
                        "outcome_table_sequential": table_s})
        print(f"\nreplayed {mode} {job}: members fixed {total}, sequential {used} (share {used / total:.3f})")
        for c in cmp:
            print(f"  [{'equal' if c['equal'] else 'DIFFERENT'}] {c['claim']}: fixed {c['fixed_verdict']} "
                  f"({c['fixed_value']}) | sequential {c['sequential_verdict']} ({c['sequential_value']})")
    n_rows, n_eq = sum(len(r["rows"]) for r in results), sum(c["equal"] for r in results for c in r["rows"])
    print(f"\nverdicts equal on {n_eq} of {n_rows} rows (replayed from {directory})")
    return finish({"replayed_from": directory, "jobs": results, "rows": n_rows, "rows_equal": n_eq,
                   "note": "sequential files computed from the fixed run's files (no integration): exact where "
                           "the sequential members are the fixed ones bit for bit, which the runs check"}, path)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", nargs="+", default=["quick", "full"], choices=["quick", "full", "smoke"])
    ap.add_argument("--jobs", nargs="+", default=list(JOBS), choices=list(JOBS))
    ap.add_argument("--json", default=None)
    ap.add_argument("--warmup", action="store_true", help="a smoke pair of each job first (compiles)")
    ap.add_argument("--replay", metavar="DIR", help="no runs: the sequential files replayed from the fixed files "
                    "of a reproduction's data folder DIR (the first of --modes names its mode)")
    a = ap.parse_args(argv)
    if a.replay:
        return main_replay(a.replay, a.modes[0], a.jobs, a.json)
    tmp = tempfile.mkdtemp(prefix="ensemble_pools_")
    # Each pair runs the sequential spec first, so that it pays the compiles of the batch shapes they share
    # (the kernel, the analyses): its seconds are an upper bound; --warmup compiles a smoke pair first.
    t = time.perf_counter()
    for job in a.jobs if a.warmup else ():
        f, s = specs("smoke", job)
        hj.run_spec(s, os.path.join(tmp, f"warm_{job}_s.h5"), progress=False)
        hj.run_spec(f, os.path.join(tmp, f"warm_{job}_f.h5"), progress=False)
    warm = time.perf_counter() - t
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, shared (load {load_avg()}); warm-up {warm:.0f} s",
          flush=True)
    results = []
    for mode in a.modes:
        for job in a.jobs:
            fixed, seq = specs(mode, job)
            pf, ps = os.path.join(tmp, f"{mode}_{job}_fixed.h5"), os.path.join(tmp, f"{mode}_{job}_seq.h5")
            rs = run(seq, ps)
            rf = run(fixed, pf)
            df, dq = hj.load(pf), hj.load(ps)
            ran = dq.regime.values >= 0
            same = bool(np.array_equal(dq.regime.values[ran], df.regime.values[ran]))
            mf, ms = int(fixed.n_lanes), int(dq.attrs["adaptive_members_run"])
            rows_f, table_f = rows_of(job, pf)
            rows_s, table_s = rows_of(job, ps)
            cmp = [{"claim": x.claim, "fixed_verdict": x.verdict, "sequential_verdict": y.verdict,
                    "equal": x.verdict == y.verdict, "fixed_value": x.helijax, "sequential_value": y.helijax,
                    "sequential_reason": y.reason} for x, y in zip(rows_f, rows_s)]
            assert [r.claim for r in rows_f] == [r.claim for r in rows_s]
            res = {"mode": mode, "job": job, "shape": list(fixed.shape), "members": fixed.ensemble.n,
                   "adaptive": seq.adaptive.to_dict(), "design": dq.attrs.get("adaptive", ""),
                   "fixed": {**rf, "members_run": mf}, "sequential": {**rs, "members_run": ms},
                   "members_share": round(ms / mf, 4), "cpu_share": round(rs["cpu_s"] / max(rf["cpu_s"], 1e-9), 4),
                   "same_member_orbits": same, "rows": cmp, "outcome_table_fixed": table_f,
                   "outcome_table_sequential": table_s}
            results.append(res)
            print(f"\n{mode} {job} {tuple(fixed.shape)} x {fixed.ensemble.n}: members fixed {mf}, sequential {ms} "
                  f"(share {ms / mf:.3f}); wall {rf['wall_s']:.1f} / {rs['wall_s']:.1f} s, CPU {rf['cpu_s']:.1f} / "
                  f"{rs['cpu_s']:.1f} s (share {res['cpu_share']:.3f}); sequential members = fixed orbits: {same}",
                  flush=True)
            for c in cmp:
                print(f"  [{'equal' if c['equal'] else 'DIFFERENT'}] {c['claim']}: fixed {c['fixed_verdict']} "
                      f"({c['fixed_value']}) | sequential {c['sequential_verdict']} ({c['sequential_value']})",
                      flush=True)
            for x, y in zip(table_f, table_s):
                print(f"  table fixed:      {x}\n  table sequential: {y}")
    n_rows = sum(len(r["rows"]) for r in results)
    n_eq = sum(c["equal"] for r in results for c in r["rows"])
    print(f"\nverdicts equal on {n_eq} of {n_rows} rows; load now {load_avg()}")
    return finish({"jobs": results, "rows": n_rows, "rows_equal": n_eq, "warmup_s": round(warm, 1),
                   "shared_machine": True, "load_end": load_avg(),
                   "order": "per job: sequential, then fixed (the sequential run pays the shared compiles)",
                   "note": "wall and CPU seconds under load from other users (niced); members run are exact"},
                  a.json)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
