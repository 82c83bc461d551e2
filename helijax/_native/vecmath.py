"""Branch-free sin, cos, tanh, exp and log in plain arithmetic, for numba loops that LLVM vectorises.

numba >= 0.62 has no SVML: a libm call inside a loop over lanes keeps that
loop scalar. These functions are straight-line arithmetic (FMA, selects, bit
casts, no calls and no data-dependent branches), so LLVM inlines them into a
lane loop and vectorises it, and every lane computes with the very same
instructions (its result does not depend on the lane's place in a vector).

* sin, cos: one Cody-Waite reduction by pi/2 (fdlibm's 33 + 33-bit split of
  pi/2, so ``k P1`` and ``k P2`` are exact for ``|k| < 2^20``, then an exact
  TwoSum and a tail), then fdlibm's ``__kernel_sin``/``__kernel_cos``
  polynomials on (r, tail). Valid for ``|x| <= 2^20 pi/2`` (1.6e6); beyond
  that they return NaN (a lane the run reports as non-finite, never a wrong value).
* exp: ``x = k ln2 + r`` (fdlibm's split of ln2), ``e^r - 1`` by its Taylor
  series to degree 13 (``|r| <= ln2/2``), scaled by ``2^k`` built from bits in
  two halves (so overflow and gradual underflow come out as IEEE's).
* tanh: ``e / (e + 2)`` with ``e = expm1(2|x|)`` from the same kernel, sign copied.
* log: fdlibm's ``f - hfsq + s (hfsq + R)`` with ``s = f / (2 + f)``, R by
  the series of ``2 atanh``; subnormals rescaled, 0, negatives, inf, NaN as IEEE.

float32 gets its own, shorter polynomials, and its own reduction in float32 (five
parts of pi/2, the first three exact; sin/cos valid for ``|x| <= 2^17 pi/2`` ≈ 2.06e5,
NaN beyond: float32 spacing there is already 0.016 rad), so its lanes stay at
twice float64's per vector.
Accuracy against numpy: tests/test_vecmath.py (<= 2 ulp).
"""

from __future__ import annotations

import hashlib
import os

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c, rounded once (llvm.fma: one vfmadd, vectorised with the loop)."""
    if not (isinstance(a, types.Float) and a == b == c):
        return None

    def codegen(context, builder, sig, args):
        ty = args[0].type
        name = "llvm.fma.f64" if isinstance(ty, ir.DoubleType) else "llvm.fma.f32"
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ty, [ty, ty, ty]), name)
        return builder.call(fn, args)

    return a(a, b, c), codegen


_INT_OF = {types.float64: types.int64, types.float32: types.int32}
_FLOAT_OF = {types.int64: types.float64, types.int32: types.float32}


@intrinsic
def as_int(typingctx, x):
    """The IEEE bits of a float as a signed integer of the same width."""
    if x not in _INT_OF:
        return None
    out = _INT_OF[x]

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(out.bitwidth))

    return out(x), codegen


@intrinsic
def as_float(typingctx, i):
    """The float whose IEEE bits are the integer ``i`` (int64 -> float64, int32 -> float32)."""
    if i not in _FLOAT_OF:
        return None
    out = _FLOAT_OF[i]

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType() if out == types.float64 else ir.FloatType())

    return out(i), codegen


# fastmath and error_model are given, never left unset: numba lets an unset one inherit the first caller's, and
# caches that compilation under the same key for every later caller and process. A kernel's
# fastmath={"contract"} compiling sin64 first fused its multiply-adds: 1021 of 2e5 results differed in the last bit
# from sin64 compiled first on its own, and which came first depended on what had run before (a CI tier's
# tests; 2026-12-21). Contracted, as every run's kernels compiled them: uncontracted lane loops were 5-40 % slower
# (four interleaved pairs, benchmarks/throughput.py). The contractions only fuse a product into the add that
# follows it; the products of the Cody-Waite reduction are exact either way and the TwoSum has none.
_JIT = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})

# --- float64 ----------------------------------------------------------------------------

_MAGIC = 6755399441055744.0  # 1.5 * 2^52: (x + M) - M rounds x to an integer, ties to even
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - _PIO2_1 - _PIO2_2
_TRIG_MAX = 1647099.3291652855  # 2^20 pi/2: k P1, k P2 exact below
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_LN2HI, _LN2LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_INVLN2 = 1.44269504088896338700e+00
_SIGN64 = np.int64(-0x8000000000000000)
_MANT64 = np.int64(0x000FFFFFFFFFFFFF)
_ONE64 = np.int64(0x3FF0000000000000)


@njit(**_JIT)
def _reduce64(x):
    """(r, tail, quadrant) with x = k pi/2 + r + tail; garbage where |x| > _TRIG_MAX (masked by callers)."""
    ok = abs(x) <= _TRIG_MAX
    t = x * _INVPIO2 + _MAGIC  # k + 1.5 2^52: its low bits are k mod 4 (no float-to-int conversion)
    kf = t - _MAGIC
    kf = kf if ok else 0.0
    r1 = x - kf * _PIO2_1  # exact: k P1 has <= 53 bits
    w = kf * _PIO2_2  # exact
    s = r1 - w
    bb = s - r1
    e = (r1 - (s - bb)) + (-w - bb)  # TwoSum: r1 - w = s + e exactly
    tail = e - kf * _PIO2_2T
    r = s + tail
    y = tail - (r - s)
    return r, y, as_int(t)


@njit(**_JIT)
def _sincos_kernel64(r, y):
    """fdlibm's __kernel_sin and __kernel_cos on r + y, |r| <= pi/4."""
    z = r * r
    v = z * r
    ps = fma(z, fma(z, fma(z, fma(z, _S6, _S5), _S4), _S3), _S2)
    s = r - ((z * (0.5 * y - v * ps) - y) - v * _S1)
    pc = z * fma(z, fma(z, fma(z, fma(z, fma(z, _C6, _C5), _C4), _C3), _C2), _C1)
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z * pc - r * y))
    return s, c


@njit(**_JIT)
def sin64(x):
    """sin(x), float64, <= 1 ulp for |x| <= 1.6e6 (NaN beyond, and for inf and NaN)."""
    r, y, q = _reduce64(x)
    s, c = _sincos_kernel64(r, y)
    a = c if q & 1 else s
    a = as_float(as_int(a) ^ ((q & 2) << 62))  # minus in quadrants 2, 3: the sign bit flipped, no select
    a = x if abs(x) < 7.450580596923828e-09 else a  # sin x = x to the last bit; keeps -0
    return a if abs(x) <= _TRIG_MAX else np.nan


@njit(**_JIT)
def cos64(x):
    """cos(x), float64, <= 1 ulp for |x| <= 1.6e6 (NaN beyond, and for inf and NaN)."""
    r, y, q = _reduce64(x)
    s, c = _sincos_kernel64(r, y)
    a = s if q & 1 else c
    a = as_float(as_int(a) ^ (((q + 1) & 2) << 62))  # minus in quadrants 1, 2
    return a if abs(x) <= _TRIG_MAX else np.nan


@njit(**_JIT)
def _em1_64(r):
    """e^r - 1 for |r| <= ln2/2: Taylor to degree 13 (truncation < 1e-17 relative)."""
    p = fma(r, 1.0 / 6227020800.0, 1.0 / 479001600.0)
    p = fma(r, p, 1.0 / 39916800.0)
    p = fma(r, p, 1.0 / 3628800.0)
    p = fma(r, p, 1.0 / 362880.0)
    p = fma(r, p, 1.0 / 40320.0)
    p = fma(r, p, 1.0 / 5040.0)
    p = fma(r, p, 1.0 / 720.0)
    p = fma(r, p, 1.0 / 120.0)
    p = fma(r, p, 1.0 / 24.0)
    p = fma(r, p, 1.0 / 6.0)
    p = fma(r, p, 0.5)
    return fma(r * r, p, r)


@njit(**_JIT)
def exp64(x):
    """exp(x), float64, <= 1 ulp; overflow to inf, gradual underflow to 0."""
    xc = 1000.0 if x > 1000.0 else x
    xc = -1000.0 if xc < -1000.0 else xc
    kf = (xc * _INVLN2 + _MAGIC) - _MAGIC
    kf = kf if kf == kf else 0.0  # NaN: any k (the result is NaN through r)
    r = (xc - kf * _LN2HI) - kf * _LN2LO
    p = _em1_64(r)
    k = np.int64(kf)
    k1 = k >> 1
    s1 = as_float((k1 + 1023) << 52)
    s2 = as_float((k - k1 + 1023) << 52)
    return ((1.0 + p) * s1) * s2


@njit(**_JIT)
def _expm1_small64(x):
    """e^x - 1 for 0 <= x <= 44 (tanh's range)."""
    kf = (x * _INVLN2 + _MAGIC) - _MAGIC
    r = (x - kf * _LN2HI) - kf * _LN2LO
    p = _em1_64(r)
    s = as_float((np.int64(kf) + 1023) << 52)
    return fma(s, p, s - 1.0)


@njit(**_JIT)
def _ratio64(e):
    """e / (e + 2) to ~0.5 ulp: the sum's and the quotient's rounding errors corrected once."""
    d = e + 2.0
    bb = d - e
    derr = (e - (d - bb)) + (2.0 - bb)  # TwoSum: e + 2 = d + derr exactly
    q = e / d
    rem = fma(-q, d, e)  # exact: e - q d
    return q + (rem - q * derr) / d


@njit(**_JIT)
def tanh64(x):
    """tanh(x), float64, <= 2 ulp (1 measured); +-0, +-inf, NaN as IEEE."""
    t = abs(x)
    t = 22.0 if t > 22.0 else t  # tanh = 1 to the last bit beyond
    e = _expm1_small64(t + t)
    z = _ratio64(e)
    return as_float(as_int(z) | (as_int(x) & _SIGN64))


@njit(**_JIT)
def log64(x):
    """log(x), float64, <= 1 ulp; subnormals, 0 (-inf), negatives (NaN), inf and NaN as IEEE."""
    sub = x < 2.2250738585072014e-308
    xs = x * 18014398509481984.0 if sub else x  # 2^54
    b = as_int(xs)
    e = ((b >> 52) & 0x7FF) - (1077 if sub else 1023)
    m = as_float((b & _MANT64) | _ONE64)
    big = m > 1.4142135623730951
    m = m * 0.5 if big else m
    dk = np.float64(e + 1 if big else e)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    R = fma(z, 2.0 / 21.0, 2.0 / 19.0)
    R = fma(z, R, 2.0 / 17.0)
    R = fma(z, R, 2.0 / 15.0)
    R = fma(z, R, 2.0 / 13.0)
    R = fma(z, R, 2.0 / 11.0)
    R = fma(z, R, 2.0 / 9.0)
    R = fma(z, R, 2.0 / 7.0)
    R = fma(z, R, 2.0 / 5.0)
    R = fma(z, R, 2.0 / 3.0)
    R = z * R
    hfsq = 0.5 * f * f
    res = dk * _LN2HI - ((hfsq - (s * (hfsq + R) + dk * _LN2LO)) - f)
    res = res if x < np.inf else x
    res = -np.inf if x == 0.0 else res
    return np.nan if x < 0.0 else res


# --- float32 ----------------------------------------------------------------------------

f32 = np.float32
_MAGIC32 = f32(12582912.0)  # 1.5 * 2^23
_SIGN32 = np.int32(-0x80000000)
_MANT32 = np.int32(0x007FFFFF)
_ONE32 = np.int32(0x3F800000)
_S1f, _S2f, _S3f, _S4f = f32(-1 / 6), f32(1 / 120), f32(-1 / 5040), f32(1 / 362880)
_C1f, _C2f, _C3f, _C4f = f32(1 / 24), f32(-1 / 720), f32(1 / 40320), f32(-1 / 3628800)
_INVLN2f = f32(1.4426950408889634)
_LN2HIf, _LN2LOf = f32(0.693359375), f32(-2.12194440e-4)  # cephes' split: k * HI exact for |k| < 2^15
_LOGHIf, _LOGLOf = f32(6.9313812256e-01), f32(9.0580006145e-06)  # fdlibm's logf split
_HALFf, _ONEf, _TWOf = f32(0.5), f32(1.0), f32(2.0)
_I1, _I2 = np.int32(1), np.int32(2)  # int32 masks: quadrant logic in 32-bit lanes


_INVPIO2f = f32(0.6366197723675814)
# pi/2 in five float32 parts: three of 7 bits (k P1, k P2, k P3 exact for |k| < 2^17, and so are
# the differences x - k P1 - k P2 - k P3), then 24 + 24 bits; 69 bits of pi/2 in all.
_PIO2_1f, _PIO2_2f, _PIO2_3f = f32(1.5625), f32(0.0081787109375), f32(0.00011730194091796875)
_PIO2_4f, _PIO2_5f = f32(3.1391647326017846e-07), f32(5.390302529957765e-15)
_TRIG_MAXf = f32(205887.4)  # 2^17 pi/2, where the exact parts end


@njit(**_JIT)
def _sincos32(x):
    """(sin kernel, cos kernel, quadrant bits, in range) for float32 x, all in float32.

    Cody-Waite by pi/2 with FMA: three exact steps, one rounded (r), and the last
    part as a tail ``y`` the kernels add to first order (sin(r + y) = s + y,
    cos(r + y) = c - r y), so r + y carries ~2^-40 relative error and each result
    one rounding of the kernels'. The quadrant comes from k's bits (no int64 lanes).
    """
    ok = abs(x) <= _TRIG_MAXf
    kf = (x * _INVPIO2f + _MAGIC32) - _MAGIC32
    kf = kf if ok else f32(0.0)
    r = fma(-kf, _PIO2_1f, x)
    r = fma(-kf, _PIO2_2f, r)
    r = fma(-kf, _PIO2_3f, r)
    y = -kf * _PIO2_5f
    r = fma(-kf, _PIO2_4f, r)
    z = r * r
    s = r + fma(r * z, fma(z, fma(z, fma(z, _S4f, _S3f), _S2f), _S1f), y)
    hz = _HALFf * z
    w = _ONEf - hz
    c = w + ((((_ONEf - w) - hz) + z * z * fma(z, fma(z, fma(z, _C4f, _C3f), _C2f), _C1f)) - r * y)
    return s, c, as_int(kf + _MAGIC32), ok  # the low bits of k + 1.5 2^23 are k mod 4


@njit(**_JIT)
def sin32(x):
    """sin(x), float32, <= 1 ulp for |x| <= 2.06e5 (NaN beyond, and for inf and NaN)."""
    s, c, q, ok = _sincos32(x)
    a = c if q & _I1 else s
    a = -a if q & _I2 else a
    a = x if abs(x) < f32(2.44140625e-04) else a
    return a if ok else f32(np.nan)


@njit(**_JIT)
def cos32(x):
    """cos(x), float32, <= 1 ulp for |x| <= 2.06e5 (NaN beyond, and for inf and NaN)."""
    s, c, q, ok = _sincos32(x)
    a = s if q & _I1 else c
    a = -a if (q + _I1) & _I2 else a
    return a if ok else f32(np.nan)


@njit(**_JIT)
def _em1_32(r):
    """e^r - 1 for |r| <= ln2/2, float32: Taylor to degree 7."""
    p = fma(r, f32(1 / 5040), f32(1 / 720))
    p = fma(r, p, f32(1 / 120))
    p = fma(r, p, f32(1 / 24))
    p = fma(r, p, f32(1 / 6))
    p = fma(r, p, _HALFf)
    return fma(r * r, p, r)


@njit(**_JIT)
def exp32(x):
    """exp(x), float32, <= 1 ulp; overflow to inf, gradual underflow to 0."""
    xc = f32(100.0) if x > f32(100.0) else x
    xc = f32(-110.0) if xc < f32(-110.0) else xc
    kf = (xc * _INVLN2f + _MAGIC32) - _MAGIC32
    kf = kf if kf == kf else f32(0.0)
    r = (xc - kf * _LN2HIf) - kf * _LN2LOf
    p = _em1_32(r)
    k = np.int32(kf)
    k1 = k >> np.int32(1)
    s1 = as_float(np.int32((k1 + np.int32(127)) << np.int32(23)))
    s2 = as_float(np.int32((k - k1 + np.int32(127)) << np.int32(23)))
    return ((_ONEf + p) * s1) * s2


@njit(**_JIT)
def tanh32(x):
    """tanh(x), float32, <= 2 ulp (1 measured); +-0, +-inf, NaN as IEEE."""
    t = abs(x)
    t = f32(10.0) if t > f32(10.0) else t
    u = t + t
    kf = (u * _INVLN2f + _MAGIC32) - _MAGIC32
    r = (u - kf * _LN2HIf) - kf * _LN2LOf
    p = _em1_32(r)
    sc = as_float(np.int32((np.int32(kf) + np.int32(127)) << np.int32(23)))
    e = fma(sc, p, sc - _ONEf)
    d = e + _TWOf
    bb = d - e
    derr = (e - (d - bb)) + (_TWOf - bb)
    q = e / d
    z = q + (fma(-q, d, e) - q * derr) / d
    return as_float(np.int32(as_int(z) | (as_int(x) & _SIGN32)))


@njit(**_JIT)
def log32(x):
    """log(x), float32, <= 1 ulp; subnormals, 0 (-inf), negatives (NaN), inf and NaN as IEEE."""
    sub = x < f32(1.17549435e-38)
    xs = x * f32(33554432.0) if sub else x  # 2^25
    b = as_int(xs)
    e = ((b >> np.int32(23)) & np.int32(0xFF)) - (np.int32(152) if sub else np.int32(127))
    m = as_float(np.int32((b & _MANT32) | _ONE32))
    big = m > f32(1.4142135)
    m = m * _HALFf if big else m
    dk = f32(e + np.int32(1) if big else e)
    f = m - _ONEf
    s = f / (_TWOf + f)
    z = s * s
    R = fma(z, f32(2 / 11), f32(2 / 9))
    R = fma(z, R, f32(2 / 7))
    R = fma(z, R, f32(2 / 5))
    R = fma(z, R, f32(2 / 3))
    R = z * R
    hfsq = _HALFf * f * f
    res = dk * _LOGHIf - ((hfsq - (s * (hfsq + R) + dk * _LOGLOf)) - f)
    res = res if x < f32(np.inf) else x
    res = f32(-np.inf) if x == f32(0.0) else res
    return f32(np.nan) if x < f32(0.0) else res


#: jaxpr primitive -> the function name per dtype (what the generated code imports).
FUNCTIONS = {"sin": "sin", "cos": "cos", "tanh": "tanh", "exp": "exp", "log": "log"}


def name(prim: str, dtype: str) -> str:
    """The function of this module that computes primitive ``prim`` in ``dtype``."""
    return FUNCTIONS[prim] + ("64" if np.dtype(dtype) == np.float64 else "32")


def source_hash() -> str:
    """A hash of this module's source: part of every generated kernel's text, hence of its cache key."""
    with open(os.path.abspath(__file__), "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()[:16]
