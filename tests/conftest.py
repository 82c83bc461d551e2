import jax

# float64 everywhere: identities are checked to 1e-6 relative and tighter.
jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from helijax import _paper  # noqa: E402

#: The paper's initial state near E2 (Sect. 3.2, Fig. 3c-f).
CHAOS_Y0 = np.array(_paper.CHAOS_Y0)
#: The inertia configuration of Sects. 3.4 and 5.
SEC34 = dict(_paper.SEC34)


@pytest.fixture
def chaos_y0():
    return CHAOS_Y0.copy()
