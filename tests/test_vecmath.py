"""The branch-free math of the native lane loops: accuracy against numpy, IEEE special values, vectorisation."""

import re

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from helijax._native import vecmath as vm  # noqa: E402

N = 10**6


def _apply(fn):
    @numba.njit(error_model="numpy")
    def apply(x, out):
        for i in range(x.size):
            out[i] = fn(x[i])

    return apply


_APPLY = {}


def evaluate(name, x):
    if name not in _APPLY:
        _APPLY[name] = _apply(getattr(vm, name))
    out = np.empty_like(x)
    _APPLY[name](x, out)
    return out


def ulps(got, ref):
    """|got - ref| in units of the last place of ref (in got's dtype); 0 where both are NaN or equal."""
    ref = ref.astype(got.dtype)
    same = (got == ref) | (np.isnan(got) & np.isnan(ref))
    err = np.abs(got.astype(np.float64) - ref.astype(np.float64)) / np.spacing(np.abs(ref)).astype(np.float64)
    return np.where(same, 0.0, err)


def samples(fn, dtype, rng):
    """10^6 arguments over the range a run reaches: half uniform, half log-uniform in magnitude (both signs)."""
    f64 = dtype == np.float64
    lo, hi = {"sin": (-1e5, 1e5), "cos": (-1e5, 1e5), "tanh": (-30.0, 30.0),
              "exp": (-745.0, 709.7) if f64 else (-103.9, 88.7),
              "log": (0.0, float(np.finfo(dtype).max) / 2)}[fn]
    half = N // 2
    tiny = 1e-300 if fn == "log" and f64 else (1e-40 if fn == "log" else 1e-10)
    mag = np.exp(rng.uniform(np.log(tiny), np.log(max(abs(lo), hi)), half))
    sign = 1.0 if fn == "log" else rng.integers(0, 2, half) * 2.0 - 1.0
    x = np.concatenate([np.clip(mag * sign, lo, hi), rng.uniform(lo, min(hi, 1e6), N - half)])
    return x.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("fn", ["sin", "cos", "tanh", "exp", "log"])
def test_within_two_ulp_of_numpy(fn, dtype):
    """<= 2 ulp over 10^6 random arguments (float32 against numpy's float64 result, rounded)."""
    x = samples(fn, dtype, np.random.default_rng(hash(fn) % 2**32))
    got = evaluate(fn + ("64" if dtype == np.float64 else "32"), x)
    ref = getattr(np, fn)(x.astype(np.float64))
    err = ulps(got, ref)
    worst = int(np.argmax(err))
    assert err[worst] <= 2.0, f"{fn}({x[worst]!r}) = {got[worst]!r}, numpy {ref[worst]!r}: {err[worst]} ulp"


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("fn", ["sin", "cos", "tanh", "exp", "log"])
def test_special_values_as_ieee(fn, dtype):
    """NaN, +-inf, +-0 (with the sign of zero) as numpy gives them; subnormal and boundary arguments too."""
    tiny = np.finfo(dtype).smallest_subnormal
    x = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, tiny, -tiny, 1.0, -1.0], dtype)
    if fn == "exp":
        x = np.concatenate([x, np.array([1e3, -1e3, 709.78, -745.1] if dtype == np.float64 else
                                        [200.0, -200.0, 88.72, -103.9], dtype)])
    got = evaluate(fn + ("64" if dtype == np.float64 else "32"), x)
    with np.errstate(all="ignore"):
        ref = getattr(np, fn)(x.astype(np.float64)).astype(dtype)
    for a, g, r in zip(x, got, ref):
        if np.isnan(r):
            assert np.isnan(g), (fn, a, g)
        elif not np.isfinite(r) or r == 0:
            assert g == r and np.signbit(g) == np.signbit(r), (fn, a, g, r)
        else:
            assert ulps(np.array([g]), np.array([r]))[0] <= 2.0, (fn, a, g, r)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_trig_beyond_range_is_nan_not_wrong(dtype):
    x = np.array([2e6, -1e7, 1e30], dtype)
    assert np.isnan(evaluate("sin" + ("64" if dtype == np.float64 else "32"), x)).all()
    assert np.isnan(evaluate("cos" + ("64" if dtype == np.float64 else "32"), x)).all()


def _has_avx2() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            return " avx2 " in fh.read()
    except OSError:
        return False


@pytest.mark.skipif(not _has_avx2(), reason="checks for x86 AVX2 packed instructions")
def test_lane_loop_with_math_vectorises():
    """A loop over lanes that calls sin, exp and log compiles to packed FMAs (no libm calls)."""
    @numba.njit(error_model="numpy", fastmath={"contract"})
    def lanes(S):
        for l in range(8):
            a = S[l]
            S[8 + l] = vm.sin64(a) * vm.exp64(a) + vm.log64(a + 2.0) * vm.cos64(a) + vm.tanh64(a)

    S = np.random.default_rng(0).uniform(-1, 1, 16)
    lanes(S)
    asm = lanes.inspect_asm(lanes.signatures[0])
    assert re.search(r"vfmadd\w*pd\s+[^\n]*%[yz]mm", asm), "the lane loop did not vectorise"
    assert not re.search(r"call\w*\s+[^\n]*(sin|cos|exp|log|tanh)", asm)
    np.testing.assert_allclose(S[8:], [np.sin(a) * np.exp(a) + np.log(a + 2.0) * np.cos(a) + np.tanh(a)
                                       for a in S[:8]], rtol=1e-14)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_trig_near_multiples_of_half_pi(dtype):
    """The floats next to k pi/2, |x| <= 1e5, where x - k pi/2 cancels to a few bits: <= 2 ulp.

    Random arguments almost never land there; a reduction that loses the low parts of
    pi/2 (or rounds r twice) shows up here as errors of thousands of ulp."""
    k = np.arange(1, 63662)
    near = (k * (np.pi / 2)).astype(dtype)
    x = np.concatenate([near, np.nextafter(near, dtype(0)), np.nextafter(near, dtype(np.inf))])
    x = np.concatenate([x, -x])
    suffix = "64" if dtype == np.float64 else "32"
    for fn in ("sin", "cos"):
        err = ulps(evaluate(fn + suffix, x), getattr(np, fn)(x.astype(np.float64)))
        worst = int(np.argmax(err))
        assert err[worst] <= 2.0, f"{fn}({x[worst]!r}): {err[worst]} ulp"


# --- numba's flag inheritance: the same bits whoever compiles first ---------------------------------------------

_FIRST_CALLER = r"""
import sys, numpy as np, numba
from helijax._native import vecmath as vm
x = np.random.default_rng(0).uniform(-50.0, 50.0, 200_000)
if sys.argv[1] == "contract":  # a kernel with FMA contraction is the first to compile sin64, as a lane loop is
    @numba.njit(fastmath={"contract"})
    def first(x):
        s = 0.0
        for i in range(x.size):
            s += vm.sin64(x[i]) * 2.0 + 1.0
        return s
    first(x[:4])
@numba.njit(error_model="numpy")
def apply(x, out):
    for i in range(x.size):
        out[i] = vm.sin64(x[i])
out = np.empty_like(x)
apply(x, out)
np.save(sys.argv[2], out)
"""


def test_the_math_rounds_the_same_whoever_compiles_it_first(tmp_path):
    """numba gives a callee with no fastmath of its own the first caller's, and caches that code under the same key
    for every later caller and process: sin64 compiled first inside a contracting kernel fused its multiply-adds,
    1021 of these 2e5 values differed in the last bit (2026-12-21), and which came first depended on what had run
    before. Two fresh processes (fresh numba caches), two orders: bitwise equal."""
    import os
    import subprocess
    import sys

    outs = []
    for order in ("contract", "alone"):
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / f"nc_{order}")}
        out = tmp_path / f"{order}.npy"
        r = subprocess.run([sys.executable, "-c", _FIRST_CALLER, order, str(out)], env=env, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        outs.append(np.load(out))
    assert np.array_equal(outs[0], outs[1]), int((outs[0] != outs[1]).sum())


def test_every_native_function_sets_its_own_fastmath():
    """The static lint behind the test above: every numba function of the package and of its kernel templates names
    fastmath (and error_model), so none inherits a caller's; an ``inline="always"`` helper is compiled as part of
    its caller, whose flags it has by design."""
    from pathlib import Path

    import helijax._native as native
    from helijax._native import lanes, spectrum

    root = Path(native.__file__).parent
    missing = []
    for path in sorted([*root.glob("*.py"), *root.glob("templates/*.tmpl")]):
        text = path.read_text(encoding="utf-8")
        for m in re.finditer(r"@(?:numba\.)?_?njit\((.*?)\)\s*(?:#[^\n]*)?\n\s*def (\w+)", text, re.S):
            args, name = m.group(1), m.group(2)
            if 'inline="always"' in args or "cache=False" in args:
                continue
            shared = re.search(r"_A?JIT\b", args) is not None  # the module's flags dict, checked below
            if not shared and not ("fastmath" in args and "error_model" in args):
                missing.append(f"{path.name}:{name}")
    assert not missing, missing
    for module in (vm, spectrum, lanes):
        for name in dir(module):
            disp = getattr(module, name)
            if isinstance(disp, numba.core.registry.CPUDispatcher):
                assert "fastmath" in disp.targetoptions and "error_model" in disp.targetoptions, (module, name)
