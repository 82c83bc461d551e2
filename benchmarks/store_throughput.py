"""Write throughput of the sweep store: the crash-safe journal store against the one before it (7d14c40).

Writes every tile of a 40 x 40 grid (160 x 160 for 512-point tiles) of synthetic data with the variables of
a real sweep (k = 5, all outputs) through ``SweepStore.write_tile``, in tiles
of 4 points (writes dominate) and of 512 points, with each store; the runs
alternate, best of ``--repeats``. The new store is timed with its default
in-place update interval (HELIJAX_APPLY_INTERVAL, 2 s) and with 0 (the HDF5
file updated after every tile). ``--compute`` also times one 512-point tile
of the Fig. 6c sweep, so the write cost can be stated as a fraction of a
sweep's time on 512-point tiles.

    python benchmarks/store_throughput.py [--repeats 3] [--compute] [--json out.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import helijax as hj
from helijax import _store
from helijax._sweep import STATE_NAMES, TileRunner, _variables
from _common import finish

BASELINE = "7d14c40"


def baseline_store(repo: str):
    """The store module as it was at BASELINE (no journal: HDF5 written in place, flushed per tile)."""
    src = subprocess.run(["git", "-C", repo, "show", f"{BASELINE}:helijax/_store.py"], capture_output=True,
                         text=True, check=True).stdout
    path = os.path.join(tempfile.mkdtemp(), "store_baseline.py")
    with open(path, "w") as fh:
        fh.write(src)
    spec = importlib.util.spec_from_file_location("store_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["store_baseline"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def write_all(mod, path: str, spec: hj.SweepSpec, tile_size: int, interval: float | None) -> float:
    """Seconds to create the file and write every tile (closing included)."""
    variables = [mod.Variable(v.name, v.dtype, v.extra_dims, v.units, v.long_name, v.attrs, v.fill)
                 for v in _variables(spec)]
    axes = [mod.Axis(a.name, np.asarray(a.values), "kg m2", a.name) for a in spec.axes]
    extra = {"exponent": (np.arange(1, spec.k + 1), "1", "exponent"), "state": (list(STATE_NAMES), "1", "state")}
    rng = np.random.default_rng(0)
    n = spec.n_points
    full = {v.name: (rng.integers(-1, 4, (n, *[k for _, k in v.extra_dims])).astype(v.dtype) if v.dtype == "int8"
                     else rng.standard_normal((n, *[k for _, k in v.extra_dims])))
            for v in variables}
    t0 = time.perf_counter()
    st = mod.SweepStore.create(path, axes=axes, variables=variables, extra_coords=extra, tile_size=tile_size,
                               config={"x": 1}, config_text="", attrs={})
    if interval is not None:
        st.apply_interval = interval
    for t in range(st.n_tiles):
        a, b = st.tile_range(t)
        st.write_tile(t, {k: v[a:b] for k, v in full.items()})
    st.set_attrs(wall_time_s=1.0)
    st.close()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--compute", action="store_true", help="also time one 512-point tile of the Fig. 6c sweep")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    old = baseline_store(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

    def grid(n):
        return hj.SweepSpec("bench", axes=(hj.Axis.linspace("I_y", 0.1, 0.6, n), hj.Axis.linspace("I_z", 0.1, 0.6, n)),
                            k=5)
    stores = [("before (7d14c40)", old, None), ("journal, default interval", _store, None),
              ("journal, interval 0", _store, 0.0)]
    rows = []
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_DIR")) as d:
        for tile_size, spec in ((4, grid(40)), (512, grid(160))):  # 400 and 50 tiles
            best = {name: float("inf") for name, _, _ in stores}
            for r in range(args.repeats):
                for name, mod, interval in stores:
                    p = os.path.join(d, f"{r}_{tile_size}_{len(rows)}_{name[:3]}.h5")
                    best[name] = min(best[name], write_all(mod, p, spec, tile_size, interval))
                    os.unlink(p)
            n_tiles = -(-spec.n_points // tile_size)
            for name, _, _ in stores:
                rows.append({"tile_size": tile_size, "store": name, "tiles": n_tiles, "wall_s": best[name],
                             "tiles_per_s": n_tiles / best[name], "ms_per_tile": 1e3 * best[name] / n_tiles})
    out = {"rows": rows}
    print(f"{'tile':>5} {'store':28s} {'tiles/s':>9} {'ms/tile':>8}")
    for row in rows:
        print(f"{row['tile_size']:5d} {row['store']:28s} {row['tiles_per_s']:9.1f} {row['ms_per_tile']:8.2f}")
    if args.compute:
        import runpy

        build = runpy.run_path(os.path.join(os.path.dirname(__file__), "..", "sweeps", "fig6c_inertia_map.py"))["build"]
        fig = build(None)
        runner = TileRunner(fig)
        flat = np.arange(20000, 20512)  # a stretch of the map's middle rows
        runner(flat[:2])  # compile
        t0 = time.perf_counter()
        runner(flat)
        t_tile = time.perf_counter() - t0
        w = {r["store"]: r["ms_per_tile"] / 1e3 for r in rows if r["tile_size"] == 512}
        extra = w["journal, default interval"] - w["before (7d14c40)"]
        extra0 = w["journal, interval 0"] - w["before (7d14c40)"]
        out.update(compute_s_per_512_tile=t_tile, extra_s_per_tile=extra, extra_s_per_tile_interval0=extra0,
                   overhead_fraction=extra / (t_tile + w["before (7d14c40)"]),
                   overhead_fraction_interval0=extra0 / (t_tile + w["before (7d14c40)"]))
        print(f"one 512-point Fig. 6c tile computes in {t_tile:.2f} s; the journal adds {1e3 * extra:.1f} ms per "
              f"tile ({100 * out['overhead_fraction']:.2f} % of a sweep's time; interval 0: "
              f"{100 * out['overhead_fraction_interval0']:.2f} %)")
    finish(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
