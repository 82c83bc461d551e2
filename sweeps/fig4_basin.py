"""Fig. 4a: basin of E1 and of the hidden chaotic attractor over (omega_x, omega_y), Table 1.

omega_z, a and b are fixed at E1, computed here by the equilibrium search
(not copied from the paper). Each initial condition is labelled by where it
goes: E1 (equilibrium output), the chaotic attractor (regime chaotic), another
attractor (another sink or a cycle), or unbounded. The paper gives no window
for Fig. 4; |omega_x|, |omega_y| <= 100 rad/s contains all three starts of
Fig. 4b.

    python sweeps/fig4_basin.py --out fig4.h5 [--resolution N] [--resume]
"""

import numpy as np

import helijax as hj

DEFAULT_RESOLUTION = 200
WINDOW = 100.0


def e1() -> np.ndarray:
    """E1: the only stable equilibrium of Table 1 in the search box."""
    stable = np.asarray(hj.find_equilibria(hj.HeliParams()).stable())
    if len(stable) != 1:
        raise ValueError(f"expected one stable equilibrium for Table 1, found {len(stable)}")
    return stable[0]


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 4a: basins over (omega_x, omega_y) with omega_z, a, b at E1."""
    n = resolution or DEFAULT_RESOLUTION
    E1 = e1()
    return hj.SweepSpec(
        name="fig4_basin",
        description=__doc__,
        axes=(hj.Axis.linspace("omega_x", -WINDOW, WINDOW, n), hj.Axis.linspace("omega_y", -WINDOW, WINDOW, n)),
        y0=tuple(E1),
        equilibria={"E1": tuple(E1)},
        k=2,
        dt=2e-3,
        t_transient=200.0,
        t_measure=200.0,
    )


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
