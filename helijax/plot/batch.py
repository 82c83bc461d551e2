"""Draw the figures of several result files in a process of its own.

``python -m helijax.plot.batch OUT_DIR FILE...`` writes each file's figures
(:func:`helijax.plot.plot_file`) into ``OUT_DIR`` and prints one JSON line per
file as it is done: ``{"path": FILE, "figures": [...]}``, or ``{"path": FILE,
"error": "..."}``. The report draws its figures this way on the second core
while its first computes the rows: both are single-threaded, and the quick
report's 50 figures took about 30 s of its wall time in-process.
"""

from __future__ import annotations

import json
import sys

from .files import plot_file


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 1:
        print("usage: python -m helijax.plot.batch OUT_DIR FILE...", file=sys.stderr)
        return 2
    out, paths = argv[0], argv[1:]
    for path in paths:
        try:
            line = {"path": path, "figures": plot_file(path, out)}
        except Exception as exc:  # the parent redraws this file in-process, where the error surfaces
            line = {"path": path, "error": f"{type(exc).__name__}: {exc}"}
        print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
