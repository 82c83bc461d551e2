"""Fig. 6b: L1, L2 and the regime versus I_y at I_x = 0.29, I_z = 0.236, from the origin.

The paper puts chaos at I_y in [0.01, 0.22] and a periodic/quasi-periodic
window at (0.22, 0.236]; the zoom axis resolves 0.18..0.28.

    python sweeps/fig6b_Iy.py --out fig6b.h5 [--resolution N] [--resume]
"""

import helijax as hj
from helijax._paper import SEC4_IY_SWEEP

DEFAULT_RESOLUTION = 400


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 6b: spectrum versus I_y."""
    n = resolution or DEFAULT_RESOLUTION
    axis = hj.Axis.zoomed("I_y", 0.01, 1.0, n, zoom=(0.18, 0.28), zoom_num=max(n // 2, 8))
    return hj.SweepSpec(name="fig6b_Iy", description=__doc__, axes=(axis,), params=SEC4_IY_SWEEP, k=3,
                        dt=2e-3, t_transient=500.0, t_measure=500.0)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
