"""Fig. 6a: L1, L2 and the regime versus I_z at I_x = 0.29, I_y = 0.233, from the origin.

The coarse axis spans 0.001..1 kg m^2 (the paper quotes intervals down to
0.0014); the zoom axis resolves the narrow chaotic window the paper puts at
I_z in [0.231, 0.245]. The 500 s transient covers the ~165 s spin-up phase.

    python sweeps/fig6a_Iz.py --out fig6a.h5 [--resolution N] [--resume]
"""

import helijax as hj
from helijax._paper import SEC4_IZ_SWEEP

DEFAULT_RESOLUTION = 400


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 6a: spectrum versus I_z."""
    n = resolution or DEFAULT_RESOLUTION
    axis = hj.Axis.zoomed("I_z", 0.001, 1.0, n, zoom=(0.20, 0.28), zoom_num=max(n // 2, 8))
    return hj.SweepSpec(name="fig6a_Iz", description=__doc__, axes=(axis,), params=SEC4_IZ_SWEEP, k=3,
                        dt=2e-3, t_transient=500.0, t_measure=500.0)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
