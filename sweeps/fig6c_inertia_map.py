"""Fig. 6c: the two-parameter map over (I_y, I_z) in [0.01, 1]^2 at I_x = 0.29 (Sect. 4).

Max Lyapunov exponent and regime at every point, from the origin, with the
regime evidence and the Floquet multipliers of the cycle at each periodic,
quasi-periodic or undetermined orbit's end (the ``floquet`` output). The
transient is 500 s: the configurations near (0.233, 0.236) stay near the
origin for ~165 s while omega_z spins up, before their attractor appears.

    python sweeps/fig6c_inertia_map.py --out fig6c.h5 [--resolution N] [--resume]
"""

import helijax as hj
from helijax._paper import FIG6_IX

DEFAULT_RESOLUTION = 200  # the paper's map


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 6c: (I_y, I_z) map at I_x = 0.29, max LE and regime."""
    n = resolution or DEFAULT_RESOLUTION
    return hj.SweepSpec(
        name="fig6c_inertia_map",
        description=__doc__,
        axes=(hj.Axis.linspace("I_y", 0.01, 1.0, n), hj.Axis.linspace("I_z", 0.01, 1.0, n)),
        params={"I_x": FIG6_IX},
        y0=(0.0, 0.0, 0.0, 0.0, 0.0),
        k=3,
        dt=2e-3,
        t_transient=500.0,
        t_measure=500.0,
        # The Floquet multipliers decide its slow cycles and tori (issue 22): the report's rows come from them.
        outputs=hj.DEFAULT_OUTPUTS + ("floquet",),
    )


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
