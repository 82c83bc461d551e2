"""Fig. 5: I_x = 0.29, I_y = 0.233, I_z = 0.236 from the origin: stable-looking, then chaos.

One run over 0..400 s with the Euler angles; its spectrum is measured after
a 300 s transient, on the attractor. The onset time of chaos and the
flapping-angle ranges are read off the time series by the report.

    python sweeps/fig5_onset.py --out fig5.h5 [--resolution N_SAVE]
"""

import helijax as hj
from helijax._paper import SEC34


def build(resolution: int | None = None) -> hj.RunsSpec:
    """Fig. 5: chaos onset from the origin at the Sect. 3.4 inertias."""
    return hj.RunsSpec(name="fig5_onset", description=__doc__, runs=(hj.Run("sec34_origin", SEC34),),
                       t1=400.0, n_save=resolution or 80001,
                       lyapunov=hj.Benettin(t_transient=300.0, t_measure=500.0))


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
