"""Fig. 7: u_lon = -k tanh(beta a), beta = 10, switched on at t = 200 s (Sect. 5, Eq. 19).

Sect. 3.4 inertias from the origin: chaos appears near 166 s, then the
control acts. k = 7 (Fig. 7a-c, the paper: a periodic orbit) and k = 18
(Fig. 7d, the paper: convergence to E3). Spectra are measured after 400 s.

    python sweeps/fig7_control.py --out fig7.h5 [--resolution N_SAVE]
"""

import helijax as hj
from helijax._paper import CONTROL_BETA, CONTROL_GAINS, CONTROL_T_ON, SEC34


def build(resolution: int | None = None) -> hj.RunsSpec:
    """Fig. 7: the controlled helicopter, k = 7 and k = 18."""
    runs = tuple(hj.Run(f"k{int(k)}", {**SEC34, "k": k, "beta": CONTROL_BETA, "t_on": CONTROL_T_ON})
                 for k in CONTROL_GAINS)
    return hj.RunsSpec(name="fig7_control", description=__doc__, runs=runs, t1=400.0,
                       n_save=resolution or 80001, lyapunov=hj.Benettin(t_transient=400.0, t_measure=200.0), k=3)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
