"""The native lane loops at 512 and 256 bits, and other slot counts W, side by side on this machine.

numba fixes the vector width once per process, so each variant runs in its own
subprocess (``throughput.py --json``: the helijax engine alone, float64, 1024
chaotic points, 2 threads), and the variants take turns, ``--rounds`` times, so
that load from other processes falls on all of them alike. Each variant's rate
is the median over rounds, each ratio the median of per-round ratios to the
default (the CPU's widest vectors, W = two vectors). The exponents' means must
agree bit for bit across variants (the width changes speed, not bits).

    python benchmarks/vector_width.py                      # k = 2 and 5, 3 rounds: ~4 min
    python benchmarks/vector_width.py --k 2 --rounds 5 --out results_vector_width.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

#: name: environment on top of the caller's (HELIJAX_AVX512 is ignored without AVX-512)
VARIANTS = {
    "default": {},
    "256-bit": {"HELIJAX_AVX512": "0"},
    "default, W = 8": {"HELIJAX_LANES": "8"},
    "256-bit, W = 16": {"HELIJAX_AVX512": "0", "HELIJAX_LANES": "16"},
}


def run_one(env_extra: dict, k: int, points: int, steps: int) -> dict:
    env = {**os.environ, **env_extra}
    cmd = [sys.executable, os.path.join(HERE, "throughput.py"), "--json", "--points", str(points),
           "--steps", str(steps), "--k", str(k)]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise SystemExit(f"vector_width: {' '.join(cmd)} failed with {env_extra}:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--k", type=int, nargs="+", default=[2, 5])
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=40_000, help="RK4 steps per run (multiple of 200)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(HERE, "results_vector_width.json"))
    a = ap.parse_args(argv)
    if a.steps % 200 or a.steps <= 0:
        ap.error(f"--steps must be a positive multiple of 200, got {a.steps}")
    if a.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {a.rounds}")
    t0 = time.perf_counter()
    for k in a.k:  # compile every variant's kernel once before timing
        for env in VARIANTS.values():
            run_one(env, k, 64, 200)
    rows, machine = [], None
    for k in a.k:
        per = {name: [] for name in VARIANTS}
        for rnd in range(a.rounds):
            for name, env in VARIANTS.items():
                r = run_one(env, k, a.points, a.steps)
                machine = r["machine"]
                per[name].append(r)
            print(f"  k = {k}: round {rnd + 1}/{a.rounds} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr,
                  flush=True)
        base = [r["tangent_steps_per_s"] for r in per["default"]]
        ref_exp = per["default"][0]["exponents_mean"]
        for name, rs in per.items():
            rate = [r["tangent_steps_per_s"] for r in rs]
            ratio = np.divide(rate, base)  # within each round
            rows.append({"k": k, "variant": name, "env": VARIANTS[name], "isa": rs[0]["isa"],
                         "lanes": rs[0].get("lanes"), "rounds_per_s": rate,
                         "median_per_s": float(np.median(rate)),
                         "ratio_to_default": float(np.median(ratio)),
                         "ratio_range": [float(ratio.min()), float(ratio.max())],
                         "other_cpu": max(r.get("other_cpu", 0.0) for r in rs),
                         "exponents_mean": rs[0]["exponents_mean"],
                         "same_bits_as_default": all(r["exponents_mean"] == ref_exp for r in rs)})
    print(f"machine: {machine['cpu']}, {machine['cores']} cores; float64, {a.points} points, {a.steps} steps, "
          f"2 threads, median of {a.rounds} interleaved rounds")
    print(f"{'k':>2}  {'variant':<18} {'ISA / width':<44} {'M/s':>7} {'/ default':>18} {'bg':>4}  bits")
    for r in rows:
        rng = f"{r['ratio_to_default']:.2f} ({r['ratio_range'][0]:.2f}-{r['ratio_range'][1]:.2f})"
        print(f"{r['k']:>2}  {r['variant']:<18} {r['isa']:<44} {r['median_per_s'] / 1e6:7.1f} {rng:>18} "
              f"{r['other_cpu']:4.1f}  {'same' if r['same_bits_as_default'] else 'DIFFERENT'}")
    out = {"machine": machine, "points": a.points, "steps": a.steps, "rounds": a.rounds, "rows": rows}
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=2)
    print(f"wrote {a.out}")
    if not all(r["same_bits_as_default"] for r in rows):
        raise SystemExit("vector_width: the exponents differ between widths (see the table)")
    return out


if __name__ == "__main__":
    main()
