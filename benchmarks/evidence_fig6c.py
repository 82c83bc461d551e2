"""Re-measure Fig. 6c points labelled quasi_periodic in an old map with the regime evidence (issue 15).

    python benchmarks/evidence_fig6c.py N [MAP.h5]   # N random quasi-periodic points of MAP (default /work/data/fig6c_200.h5)

For each point: today's exponents (native backend, the map's settings), the
label from the exponents alone, the label with the evidence, its flags, the
base frequencies, the 0-1 test's K, the time measured, and the peaks in Hz.
"""
import time, sys, numpy as np, helijax as hj
from helijax._evidence import EvidenceFlag, regime_with_evidence
from helijax._model import batch_axes
from helijax._paper import FIG6_IX
n = int(sys.argv[1])
d = hj.load(sys.argv[2] if len(sys.argv) > 2 else '/work/data/fig6c_200.h5')
r = d['regime'].values
iy, iz = np.nonzero(r == hj.Regime.QUASI_PERIODIC)
rng = np.random.default_rng(0); sel = rng.choice(len(iy), n, replace=False)
Iy = d['I_y'].values[iy[sel]]; Iz = d['I_z'].values[iz[sel]]
p = hj.HeliParams(I_x=FIG6_IX, I_y=Iy, I_z=Iz)
spec = hj.Benettin(dt=2e-3, t_transient=500.0, t_measure=500.0, norm_dims=3)
t = time.perf_counter()
res = hj.lyapunov_batch(hj.vector_field, np.zeros((n, 5)), p, in_axes=batch_axes(p), k=3, spec=spec,
                        early_exit=hj.EarlyExit())
t_ly = time.perf_counter() - t
t = time.perf_counter()
ev = regime_with_evidence(hj.vector_field, res, p, in_axes=batch_axes(p))
t_ev = time.perf_counter() - t
print(f"lyapunov {t_ly:.1f} s (native, k=3), evidence {t_ev:.1f} s (XLA, incl. compile)")
for i in range(n):
    f = ev["frequency"][i]; f = f[np.isfinite(f)]
    print(f"I_y={Iy[i]:.4f} I_z={Iz[i]:.4f} L={np.round(np.asarray(res.exponents[i]),4)} se={np.round(np.asarray(res.stderr[i]),4)} "
          f"exp:{hj.Regime(int(ev['regime_exponents'][i])).name} -> {hj.Regime(int(ev['regime'][i])).name} "
          f"[{EvidenceFlag.describe(ev['regime_evidence'][i])}] base={np.round(ev['base_frequency'][i],5)} "
          f"K={ev['k01'][i]:.2f} T={ev['t_measure_used'][i]:.0f} f={np.round(f[:5],4)}")
