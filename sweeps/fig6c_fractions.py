"""Fig. 6c as probabilities: a coarse (I_y, I_z) map over [0.01, 1]^2 (I_x = 0.29) with an ensemble per cell.

Each cell runs 16 members within 1e-3 of the origin (seed 0) with the
settings of sweeps/fig6c_inertia_map.py: the regime shares per cell (the
chaotic share is the map helijax plot draws), the number of attractors the
members found, and the shares of the paper's regions. 16 members, not 32,
keep a map affordable; a cell's interval is then about +-0.2 wide.

    python sweeps/fig6c_fractions.py --out fig6c_fractions.h5 [--resolution N] [--resume]
"""

import dataclasses

import helijax as hj
from helijax.sweeps import fig6c_inertia_map

DEFAULT_RESOLUTION = 24
MEMBERS = 16


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 6c: regime fractions on a coarse (I_y, I_z) map."""
    # The map's own settings (sweeps/fig6c_inertia_map.py), with an ensemble per cell.
    return dataclasses.replace(fig6c_inertia_map.build(resolution or DEFAULT_RESOLUTION), name="fig6c_fractions",
                               description=__doc__, ensemble=hj.Ensemble(n=MEMBERS, scale=1e-3, seed=0))


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
