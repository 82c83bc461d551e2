"""Fig. 4b: three trajectories with omega_z, a, b at E1: two in the sink basin, one chaotic.

Starts (omega_x, omega_y) = (35, 35), (-20, 0) and (60, 0), the rest at E1
(computed, as in sweeps/fig4_basin.py).

    python sweeps/fig4b_trajectories.py --out fig4b.h5 [--resolution N_SAVE]
"""

import numpy as np

import helijax as hj
from helijax._paper import FIG4B_STARTS

#: Run names: the colour of Fig. 4b and the start, e.g. black_m20_0 for (-20, 0).
STARTS = {f"{colour}_{wx:g}_{wy:g}".replace("-", "m"): (wx, wy)
          for colour, (wx, wy) in zip(("blue", "black", "chaotic"), FIG4B_STARTS)}


def build(resolution: int | None = None) -> hj.RunsSpec:
    """Fig. 4b: three trajectories from the basin plane."""
    E1 = np.asarray(hj.find_equilibria(hj.HeliParams()).stable())[0]  # E1, as in fig4_basin.py
    runs = tuple(hj.Run(name, {}, (wx, wy, *E1[2:])) for name, (wx, wy) in STARTS.items())
    return hj.RunsSpec(name="fig4b_trajectories", description=__doc__, runs=runs, t1=100.0,
                       n_save=resolution or 20001, k=2)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
