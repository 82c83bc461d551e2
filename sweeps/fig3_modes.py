"""Fig. 3: the sink mode from the origin and the chaotic mode from [-54, -0.7, 4, 2, 6] (Table 1).

Time series with the Euler angles of Eq. 5 over 0..200 s, and each run's
Lyapunov spectrum with standard errors (Benettin/QR, the engine defaults).

    python sweeps/fig3_modes.py --out fig3.h5 [--resolution N_SAVE]
"""

import helijax as hj
from helijax._paper import CHAOS_Y0


def build(resolution: int | None = None) -> hj.RunsSpec:
    """Fig. 3: sink and chaotic modes of Table 1."""
    return hj.RunsSpec(
        name="fig3_modes",
        description=__doc__,
        runs=(hj.Run("sink", {}, (0.0, 0.0, 0.0, 0.0, 0.0)), hj.Run("chaos", {}, CHAOS_Y0)),
        t1=200.0,
        n_save=resolution or 40001,
    )


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
