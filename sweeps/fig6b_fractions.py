"""Fig. 6b as probabilities: the share of orbits in each regime versus I_y (I_x = 0.29, I_z = 0.236).

The paper puts chaos at I_y in [0.01, 0.22] and a periodic/quasi-periodic
window at (0.22, 0.236]. The axis spans 0.01..0.30 with a denser zoom over
0.20..0.25 (both windows' shared edge and the periodic window); every I_y
runs 32 members within 1e-3 of the origin (seed 0), with the settings of
sweeps/fig6b_Iy.py.

    python sweeps/fig6b_fractions.py --out fig6b_fractions.h5 [--resolution N] [--resume]
"""

import helijax as hj
from helijax._paper import SEC4_IY_SWEEP

DEFAULT_RESOLUTION = 30
MEMBERS = 32


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 6b: regime fractions over an ensemble near the origin, versus I_y."""
    n = resolution or DEFAULT_RESOLUTION
    axis = hj.Axis.zoomed("I_y", 0.01, 0.30, n, zoom=(0.20, 0.25), zoom_num=n)
    return hj.SweepSpec(name="fig6b_fractions", description=__doc__, axes=(axis,), params=SEC4_IY_SWEEP,
                        y0=(0.0, 0.0, 0.0, 0.0, 0.0), ensemble=hj.Ensemble(n=MEMBERS, scale=1e-3, seed=0), k=3,
                        dt=2e-3, t_transient=500.0, t_measure=500.0)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
