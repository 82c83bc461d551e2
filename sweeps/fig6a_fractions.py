"""Fig. 6a as probabilities: the share of orbits that end in each regime versus I_z (I_x = 0.29, I_y = 0.233).

One orbit from the origin per I_z is a sample: near the paper's chaotic window
a start 1e-3 away can land on another attractor. Here every I_z runs an
ensemble of 32 members, each within 1e-3 (max norm, every component) of the
origin, the same 32 offsets at every I_z (common random numbers, seed 0), with
the settings of sweeps/fig6a_Iz.py. The default grid's step, 5e-4, is the
distance over which one orbit was seen to change attractor.

    python sweeps/fig6a_fractions.py --out fig6a_fractions.h5 [--resolution N_IZ] [--resume]
"""

import helijax as hj
from helijax._paper import SEC4_IZ_SWEEP

DEFAULT_RESOLUTION = 61
MEMBERS = 32
#: I_z window of the issue: the paper's chaotic window [0.231, 0.245] and a margin on each side.
IZ_RANGE = (0.22, 0.25)


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 6a: regime fractions over an ensemble near the origin, versus I_z."""
    n = resolution or DEFAULT_RESOLUTION
    return hj.SweepSpec(name="fig6a_fractions", description=__doc__, axes=(hj.Axis.linspace("I_z", *IZ_RANGE, n),),
                        params=SEC4_IZ_SWEEP, y0=(0.0, 0.0, 0.0, 0.0, 0.0),
                        ensemble=hj.Ensemble(n=MEMBERS, scale=1e-3, seed=0), k=3,
                        dt=2e-3, t_transient=500.0, t_measure=500.0)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
