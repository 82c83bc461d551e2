"""Issue 10's test of the verdicts: the quick reproduction with --backend native and with --backend xla.

Both runs go on this machine, one after the other; the script then compares
the two reports row by row: the verdict column must be the same on every
row (individual orbits may differ, and so may the helijax column). Prints a
table of the rows (the differing ones first) and writes JSON.

    python benchmarks/backend_verdicts.py [--mode quick|smoke] [--out DIR] [--json FILE]
    python benchmarks/backend_verdicts.py --compare A/report.md B/report.md   # two reports already written
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import finish  # noqa: E402

from helijax import _report as rep  # noqa: E402


def table_rows(report: str) -> list[dict[str, str]]:
    """The claims table of a report as dicts (claim, paper, helijax, settings, verdict, reason)."""
    lines = rep.report_table(Path(report).read_text(encoding="utf-8")).splitlines()[2:]
    out = []
    for ln in lines:
        cells = [c.strip().replace("\\|", "|") for c in ln.replace("\\|", "\x00").strip("|").split("|")]
        cells = [c.replace("\x00", "|") for c in cells]
        out.append(dict(zip(("claim", "paper", "helijax", "settings", "verdict", "reason"), cells)))
        out[-1]["verdict"] = out[-1]["verdict"].strip("*")
    return out


def compare(a: list[dict], b: list[dict]) -> list[dict]:
    """Row by row, by claim (each claim once per report): both verdicts and both values."""
    bb = {r["claim"]: r for r in b}
    rows = []
    for r in a:
        o = bb.get(r["claim"])
        rows.append({"claim": r["claim"], "native": r["verdict"], "xla": o["verdict"] if o else "(missing)",
                     "same": o is not None and o["verdict"] == r["verdict"],
                     "native_value": r["helijax"], "xla_value": o["helijax"] if o else ""})
    rows += [{"claim": c, "native": "(missing)", "xla": bb[c]["verdict"], "same": False, "native_value": "",
              "xla_value": bb[c]["helijax"]} for c in bb if c not in {r["claim"] for r in a}]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", default="quick", choices=("quick", "smoke"))
    ap.add_argument("--out", default="backend_verdicts", help="directory for the two reproductions")
    ap.add_argument("--compare", nargs=2, metavar=("NATIVE_REPORT", "XLA_REPORT"), default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    walls = {}
    if args.compare:
        reports = dict(zip(("native", "xla"), args.compare))
    else:
        reports = {}
        for backend in ("native", "xla"):
            t0 = time.perf_counter()
            reports[backend] = rep.reproduce(args.mode, os.path.join(args.out, backend), progress=False,
                                             backend=backend)
            walls[backend] = time.perf_counter() - t0
            print(f"{backend}: {reports[backend]} in {walls[backend]:.0f} s", flush=True)
    rows = compare(table_rows(reports["native"]), table_rows(reports["xla"]))
    n_same = sum(r["same"] for r in rows)
    print(f"\n{n_same} of {len(rows)} rows have the same verdict with --backend native and --backend xla"
          + (f" (wall: native {walls['native']:.0f} s, xla {walls['xla']:.0f} s)" if walls else ""))
    print("\n| claim | native | xla | native value | xla value |\n|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: r["same"]):
        if not r["same"] or "M =" in r["native_value"]:  # the differing rows, and every ensemble row
            print(f"| {r['claim']} | {r['native']} | {r['xla']} | {r['native_value'][:90]} | {r['xla_value'][:90]} |")
    finish({"benchmark": "backend_verdicts", "mode": args.mode, "reports": reports, "wall_s": walls,
            "rows": rows, "same": n_same, "total": len(rows), "load_average_at_end": os.getloadavg()}, args.json)
    return 0 if n_same == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
