"""Fig. 6d: the four marked points of the (I_y, I_z) map (I_x = 0.29), from the origin.

Paper: (0.239, 0.238) chaotic, L1 = 0.19, L2 = 0; (0.053, 0.1) quasi-periodic,
L1 = L2 = 0; (0.233, 0.254) periodic, L1 = 0, L2 = -0.18; (0.55, 0.5) stable,
L1 = -0.41, L2 = -0.59. Spectra after a 500 s transient at the default step.

    python sweeps/fig6d_points.py --out fig6d.h5 [--resolution N_SAVE]
"""

import helijax as hj
from helijax._paper import FIG6_IX, FIG6D_POINTS


def build(resolution: int | None = None) -> hj.RunsSpec:
    """Fig. 6d: trajectories and spectra at the four marked points."""
    runs = tuple(hj.Run(name, {"I_x": FIG6_IX, "I_y": iy, "I_z": iz}) for name, (iy, iz) in FIG6D_POINTS.items())
    return hj.RunsSpec(name="fig6d_points", description=__doc__, runs=runs, t1=600.0,
                       n_save=resolution or 60001, lyapunov=hj.Benettin(t_transient=500.0, t_measure=500.0))


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
