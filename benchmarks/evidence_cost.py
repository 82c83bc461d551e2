"""The added cost of the regime evidence on a small Fig. 6c map (issue 15): the same sweep without and with it.

    python benchmarks/evidence_cost.py RESOLUTION   # e.g. 20: a 20 x 20 map, twice, files in /tmp
"""
import time, os, sys, numpy as np, helijax as hj
from helijax.sweeps.fig6c_inertia_map import build
from helijax._sweep import OUTPUTS, EVIDENCE_OUTPUTS
from helijax._evidence import EvidenceFlag
import dataclasses
n = int(sys.argv[1])
base = build(n)
ev = dataclasses.replace(base, outputs=OUTPUTS + EVIDENCE_OUTPUTS)
res = {}
for name, spec in (("base", base), ("evidence", ev)):
    p = f"/tmp/evidence_cost_{name}_{n}.h5"
    if os.path.exists(p): os.remove(p)
    t = time.perf_counter(); hj.run_sweep(spec, p, progress=False); res[name] = time.perf_counter() - t
    print(name, f"{res[name]:.1f} s", flush=True)
print(f"added cost: {res['evidence'] - res['base']:.1f} s = {100 * (res['evidence'] / res['base'] - 1):.0f} % of the map")
d = hj.load(f"/tmp/evidence_cost_evidence_{n}.h5"); b = hj.load(f"/tmp/evidence_cost_base_{n}.h5")
r0, r1 = b["regime"].values.ravel(), d["regime"].values.ravel()
ex = (d["regime_evidence"].values.ravel() & 1) != 0
print("examined", ex.sum(), "of", r0.size)
for k in np.unique(r0[ex]):
    m = ex & (r0 == k)
    print(hj.Regime(k).name, "->", {hj.Regime(j).name: int((r1[m] == j).sum()) for j in np.unique(r1[m])})
