"""Fig. 7, tested: does the outcome of switching the control on depend on when it is switched on?

The control acts on a chaotic orbit, so where it lands depends on the chaotic
state at t_on. This sweeps k in {7, 18} and t_on over 200..210 s, and labels
each run by regime and by the stable equilibrium it reaches (found by the
equilibrium search of the controlled system, not copied from the paper).

    python sweeps/fig7_switch_on.py --out fig7_switch_on.h5 [--resolution N] [--resume]
"""

import numpy as np

import helijax as hj
from helijax._paper import CONTROL_BETA, CONTROL_GAINS, CONTROL_T_ON, SEC34

DEFAULT_RESOLUTION = 64


def stable_equilibria(gains=CONTROL_GAINS) -> dict[str, tuple[float, ...]]:
    """The stable equilibria of the controlled system at each gain, named ``k<k>_S<i>``."""
    out = {}
    for k in gains:
        for i, s in enumerate(np.asarray(hj.find_equilibria(hj.HeliParams(**SEC34, k=k, beta=CONTROL_BETA)).stable())):
            out[f"k{int(k)}_S{i}"] = tuple(float(v) for v in s)
    return out


def build(resolution: int | None = None) -> hj.SweepSpec:
    """Fig. 7: outcome of the control versus k and switch-on time."""
    n = resolution or DEFAULT_RESOLUTION
    return hj.SweepSpec(name="fig7_switch_on", description=__doc__,
                        axes=(hj.Axis.of("k", CONTROL_GAINS), hj.Axis.linspace("t_on", CONTROL_T_ON, CONTROL_T_ON + 10.0, n)),
                        params={**SEC34, "beta": CONTROL_BETA}, equilibria=stable_equilibria(), k=3,
                        t_transient=400.0, t_measure=200.0)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
