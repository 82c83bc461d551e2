import jax

# float64 everywhere: identities are checked to 1e-6 relative and tighter.
jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

#: The paper's initial state near E2 (Sect. 3.2, Fig. 3c-f).
CHAOS_Y0 = np.array([-54.0, -0.7, 4.0, 2.0, 6.0])
#: The inertia configuration of Sects. 3.4 and 5.
SEC34 = dict(I_x=0.29, I_y=0.233, I_z=0.236)


@pytest.fixture
def chaos_y0():
    return CHAOS_Y0.copy()
