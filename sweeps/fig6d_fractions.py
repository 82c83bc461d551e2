"""Fig. 6d as probabilities: the four marked points of the (I_y, I_z) map (I_x = 0.29), each with an ensemble.

The issue that made ensembles (issue 10) began here: from the origin at
(0.239, 0.238) the native RK4 orbit, the XLA RK4 orbit and the Dopri8 orbit
end on three different attractors. So each point runs 32 members within 1e-3
of the origin (seed 0) with the settings of sweeps/fig6c_inertia_map.py, and
the report states the share of members that end in the claimed regime and
the exponents of those that do. The grid is the product of the points' I_y
and I_z values (4 x 4 cells, the four marked points among them): a sweep is
a grid, and the twelve extra cells cost 3/4 of a minute.

    python sweeps/fig6d_fractions.py --out fig6d_fractions.h5 [--resolution MEMBERS] [--resume]
"""

import dataclasses

import helijax as hj
from helijax._paper import FIG6D_POINTS
from helijax.sweeps import fig6c_inertia_map

#: Members per point (``--resolution`` sets it).
DEFAULT_MEMBERS = 32


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 6d: regime fractions at the four marked points; ``resolution`` is the number of members."""
    ys = sorted({iy for iy, _ in FIG6D_POINTS.values()})
    zs = sorted({iz for _, iz in FIG6D_POINTS.values()})
    return dataclasses.replace(fig6c_inertia_map.build(2), name="fig6d_fractions", description=__doc__,
                               axes=(hj.Axis.of("I_y", ys), hj.Axis.of("I_z", zs)),
                               ensemble=hj.Ensemble(n=resolution or DEFAULT_MEMBERS, scale=1e-3, seed=0))


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
