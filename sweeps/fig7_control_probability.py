"""Fig. 7 as probabilities: the chance that u_lon = -k tanh(beta a) (Eq. 19, beta = 10) reaches each attractor.

Sect. 3.4 inertias. The control acts on a chaotic orbit, so where it lands
depends on the chaotic state at switch-on: here each k runs t_on over
200..210 s and, at each t_on, 32 members within 1e-3 of the origin (seed 0),
so that an outcome's share is over switch-on times and members. The stable
equilibria of the controlled system at every k are found by the equilibrium
search (none copied from the paper) and given as known equilibria, so the
file says which one each member reached; the paper's gains 7 and 18 are
among the k values.

    python sweeps/fig7_control_probability.py --out fig7_prob.h5 [--resolution N_T_ON] [--resume]
"""

import helijax as hj
from helijax._paper import CONTROL_BETA, CONTROL_GAINS, CONTROL_T_ON, SEC34
from helijax.sweeps.fig7_switch_on import stable_equilibria

DEFAULT_RESOLUTION = 8
#: Members are the independent draws: a member's runs at the switch-on times share its orbit up to 200 s
#: and, measured, nearly always its outcome (the report's interval counts them as clusters).
MEMBERS = 32
#: The gains: the paper's two and four around them.
GAINS = tuple(sorted({*CONTROL_GAINS, 4.0, 10.0, 14.0, 22.0}))


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 7: the outcome of the control versus k, over switch-on times and members."""
    n = resolution or DEFAULT_RESOLUTION
    return hj.SweepSpec(name="fig7_control_probability", description=__doc__,
                        axes=(hj.Axis.of("k", GAINS), hj.Axis.linspace("t_on", CONTROL_T_ON, CONTROL_T_ON + 10.0, n)),
                        params={**SEC34, "beta": CONTROL_BETA}, y0=(0.0, 0.0, 0.0, 0.0, 0.0),
                        ensemble=hj.Ensemble(n=MEMBERS, scale=1e-3, seed=0), equilibria=stable_equilibria(GAINS), k=3,
                        t_transient=400.0, t_measure=200.0)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
