"""numba helpers the generated native kernels call once per block and lane (not in the lane loops).

:func:`runaway` is the run-away test of :func:`helijax._analysis.regimes.growth` on the block
norms a lane has so far, in the kernel (tests/test_native.py checks it against
``growth`` on random inputs, with ``growth``'s own thresholds).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})  # explicit, as its kernels: see _vecmath._JIT
def runaway(bn, m, z_sigma, dominance, late_frac):
    """True where the first ``m`` block norms ``bn`` grow as :func:`helijax._analysis.regimes.growth` calls unbounded.

    Block i sits at time i + 0.5 (the test is invariant to the time unit):
    the least-squares slope must exceed ``z_sigma`` standard errors, the rise
    over the blocks ``dominance`` times the scatter about the least-squares
    parabola, and the slope of the second half ``late_frac`` times the overall one.
    """
    if m < 3:
        return False
    mt = 0.0
    my = 0.0
    for i in range(m):
        mt += i + 0.5
        my += bn[i]
    mt /= m
    my /= m
    sxx = 0.0
    sxy = 0.0
    for i in range(m):
        sxx += (i + 0.5 - mt) ** 2
        sxy += (i + 0.5 - mt) * (bn[i] - my)
    slope = sxy / sxx
    ss = 0.0
    for i in range(m):
        e = bn[i] - (my + slope * (i + 0.5 - mt))
        ss += e * e
    se = math.sqrt(ss / max(m - 2, 1)) / math.sqrt(sxx)
    # Scatter about the parabola (as _regimes.curved_scatter): u is t^2 made orthogonal to 1 and t.
    mu = 0.0
    for i in range(m):
        mu += (i + 0.5 - mt) ** 2
    mu /= m
    pu = 0.0
    for i in range(m):
        pu += ((i + 0.5 - mt) ** 2 - mu) * (i + 0.5 - mt)
    pu /= sxx
    uu = 0.0
    ru = 0.0
    for i in range(m):
        u = (i + 0.5 - mt) ** 2 - mu - pu * (i + 0.5 - mt)
        e = bn[i] - (my + slope * (i + 0.5 - mt))
        uu += u * u
        ru += e * u
    c2 = ru / uu if uu > 0 else 0.0
    sq = 0.0
    for i in range(m):
        u = (i + 0.5 - mt) ** 2 - mu - pu * (i + 0.5 - mt)
        e = bn[i] - (my + slope * (i + 0.5 - mt)) - c2 * u
        sq += e * e
    qscatter = math.sqrt(sq / max(m - 3, 1))
    h = m // 2
    lt = 0.0
    ly = 0.0
    for i in range(h, m):
        lt += i + 0.5
        ly += bn[i]
    lt /= m - h
    ly /= m - h
    lxx = 0.0
    lxy = 0.0
    for i in range(h, m):
        lxx += (i + 0.5 - lt) ** 2
        lxy += (i + 0.5 - lt) * (bn[i] - ly)
    late = lxy / lxx
    rise = slope * (m - 1)
    return slope > z_sigma * se and rise > dominance * qscatter and late >= late_frac * slope
