"""The verdicts of two ``helijax reproduce`` reports side by side (issue 27: an adaptive --full run against a
non-adaptive one): every claim whose verdict differs, with both rows' reasons, and the claims only one has.

    python benchmarks/compare_reports.py BASE/report.md ADAPTIVE/report.md [--json out.json]
"""

from __future__ import annotations

import argparse
import json


def rows(path: str) -> dict[str, dict[str, str]]:
    """claim -> its row's cells, from a report's claims table."""
    out = {}
    for line in open(path, encoding="utf-8"):
        if not line.startswith("| ") or line.startswith(("| claim |", "| ---", "|---")):
            continue
        cells = [c.strip() for c in line.strip()[1:-1].split(" | ")]
        if len(cells) >= 5:
            out[cells[0]] = {"paper": cells[1], "helijax": cells[2], "verdict": cells[4].strip("*"),
                             "reason": cells[5] if len(cells) > 5 else ""}
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("other")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    b, o = rows(a.base), rows(a.other)
    same = [c for c in b if c in o and b[c]["verdict"] == o[c]["verdict"]]
    diff = [c for c in b if c in o and b[c]["verdict"] != o[c]["verdict"]]
    print(f"{len(b)} claims in {a.base}, {len(o)} in {a.other}: {len(same)} with the same verdict, {len(diff)} differ")
    for c in diff:
        print(f"- {c}: {b[c]['verdict']} -> {o[c]['verdict']}\n    base:  {b[c]['helijax']}\n    other: {o[c]['helijax']}"
              f"\n    reason: {o[c]['reason']}")
    for c in sorted(set(b) ^ set(o)):
        print(f"- only in {'base' if c in b else 'other'}: {c}")
    out = {"same": len(same), "differ": [{"claim": c, "base": b[c], "other": o[c]} for c in diff],
           "only_base": sorted(set(b) - set(o)), "only_other": sorted(set(o) - set(b))}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


if __name__ == "__main__":
    main()
