"""float32 against float64 with the native CPU backend: labels and L1 on a Fig. 6c-like grid.

The same comparison as ``gpu_check.py`` runs on a GPU with XLA; this one
runs here. It prints where float32 gives another label than float64 on the
points float64 calls non-chaotic, and how far L1 moves in standard errors.

    python benchmarks/float32_check.py [--grid 24] [--json out.json]
"""

from __future__ import annotations

import argparse

import jax

from _common import cpu_model, finish
from gpu_check import agreement


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=24)
    ap.add_argument("--k", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    agr = agreement(jax.local_devices(), a.grid, a.k, backend="native")
    print(f"machine: {cpu_model()}; native backend; {agr['points']} points, k={a.k}")
    print(f"labels agree on {agr['label_agreement_non_chaotic']:.1%} of the {agr['non_chaotic']} non-chaotic points "
          f"({agr['label_agreement_all']:.1%} of all); max |dL1| = {agr['max_abs_dL1']:.3g}; "
          f"{agr['frac_within_3se']:.1%} of L1 within 3 s.e.; worst {agr['worst']}")
    for d in agr["label_differs"]:
        print(f"  label differs: {d}")
    return finish({"backend": "native", **agr}, a.json)


if __name__ == "__main__":
    main()
