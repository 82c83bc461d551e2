"""The native CPU backend and the batch engine: agreement with the reference kernel, early exits, fallbacks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._native import kernel as _native
from helijax._analysis.regimes import Regime, classify

from conftest import CHAOS_Y0

SHORT = hj.Benettin(dt=0.01, t_transient=5.0, t_measure=20.0, t_renorm=0.5, n_blocks=4)


def lorenz(t, y, args):
    s, r, b = args
    return jnp.stack([s * (y[1] - y[0]), y[0] * (r - y[2]) - y[1], y[0] * y[1] - b * y[2]])


def linear(t, y, A):
    return A @ y


def forced(t, y, w):
    # A damped Duffing oscillator with forcing: non-autonomous, uses cos(w t).
    return jnp.array([y[1], -0.2 * y[1] + y[0] - y[0] ** 3 + 0.3 * jnp.cos(w * t)])


HELI = hj.Benettin(dt=1e-3, t_transient=1.0, t_measure=4.0, t_renorm=0.1, n_blocks=4)


@pytest.mark.parametrize("f, y0, args, k, spec", [
    (lorenz, [1.0, 1.0, 1.0], (10.0, 28.0, 8 / 3), 3, SHORT),
    (linear, [1.0, 0.5, -0.2], np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [0.0, 0.0, 0.3]]), 3, SHORT),
    # Tier 2: two more kernels' compiles (20 s); tier 1 keeps Lorenz, the linear field and the controlled helicopter.
    pytest.param(forced, [0.1, 0.0], 1.2, 2, SHORT, marks=pytest.mark.slow),
    pytest.param(hj.vector_field, CHAOS_Y0, hj.HeliParams(), 5, HELI, marks=pytest.mark.slow),
    (hj.vector_field, CHAOS_Y0, hj.HeliParams(k=18.0, t_on=2.0), 3, HELI),  # with the tanh feedback
])
def test_native_matches_reference_kernel(f, y0, args, k, spec):
    """Same algorithm, JAX-derived tangents either way: equal to rounding over a short (chaotic) run."""
    ref = hj.lyapunov_spectrum(f, jnp.asarray(y0), args, k=k, dt=spec.dt, t_transient=spec.t_transient,
                               t_measure=spec.t_measure, t_renorm=spec.t_renorm, n_blocks=spec.n_blocks)
    nat = hj.lyapunov_batch(f, np.asarray(y0)[None], args, k=k, spec=spec, backend="native")
    np.testing.assert_allclose(nat.exponents[0], ref.exponents, rtol=0, atol=1e-8)
    # The native code fuses multiply-adds (FMA) where XLA does not: a chaotic
    # orbit amplifies that last-bit difference to ~1e-8 over these runs.
    np.testing.assert_allclose(nat.final_state[0], ref.final_state, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(nat.block_norm[0], ref.block_norm, rtol=1e-9)
    assert int(nat.status[0]) == int(ref.status) == hj.Status.OK


def oscillator(t, y, w):
    return jnp.stack([y[1], -w * w * y[0]])


@pytest.mark.parametrize("backend", ["native", "xla"])
def test_block_means_of_a_linear_oscillator_are_the_exact_solution_sampled(backend):
    """x = A cos(w t), v = -A w sin(w t): the block means of y and |y| are the exact solution's
    means over the QR times of the block (RK4 at w dt = 2 pi 1e-3 is exact to ~1e-11 here)."""
    w, A = 2.0 * np.pi, 1.5
    spec = hj.Benettin(dt=1e-3, t_transient=0.25, t_measure=3.2, t_renorm=0.1, n_blocks=4)
    r = hj.lyapunov_batch(oscillator, np.array([[A, 0.0]]), w, k=2, spec=spec, backend=backend)
    rpb = spec.renorms_per_block
    t = spec.t_transient + spec.t_renorm * np.arange(1, spec.n_blocks * rpb + 1).reshape(spec.n_blocks, rpb)
    exact = np.stack([A * np.cos(w * t), -A * w * np.sin(w * t)], -1)  # (blocks, rpb, 2)
    assert r.block_state_mean.shape == r.block_abs_mean.shape == (1, spec.n_blocks, 2)
    np.testing.assert_allclose(r.block_state_mean[0], exact.mean(axis=1), rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.block_abs_mean[0], np.abs(exact).mean(axis=1), rtol=0, atol=1e-8)
    # 8 samples per 0.8 s block are not a whole period: the means are not zero, the test can tell.
    assert np.abs(r.block_state_mean[0]).max() > 0.05


def test_block_means_native_equal_xla_and_are_masked_after_an_early_exit():
    A = np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [0.0, 0.0, -0.3]])
    y0 = np.array([[1.0, 0.5, -0.2]])
    nat = hj.lyapunov_batch(linear, y0, A, k=3, spec=SHORT, backend="native")
    xla = hj.lyapunov_batch(linear, y0, A, k=3, spec=SHORT, backend="xla")
    for name in ("block_state_mean", "block_abs_mean"):
        np.testing.assert_allclose(getattr(nat, name), getattr(xla, name), rtol=1e-12, atol=1e-15, err_msg=name)
    assert np.all(nat.block_abs_mean >= np.abs(nat.block_state_mean))
    # An orbit that escapes (|y| > 1e8 in block 19): its means are NaN from that block on, like block_norm.
    spec = hj.Benettin(dt=0.01, t_transient=0.0, t_measure=40.0, t_renorm=0.5, n_blocks=20)
    for backend in ("native", "xla"):
        grow = hj.lyapunov_batch(linear, y0, np.diag([0.5, 0.4, 0.3]), k=3, backend=backend, spec=spec)
        assert int(grow.status[0]) == hj.Status.ESCAPED
        bad = np.isnan(grow.block_norm[0])
        assert bad.sum() == 2 and bad[-1]
        for name in ("block_state_mean", "block_abs_mean"):
            m = getattr(grow, name)[0]
            assert np.isnan(m[bad]).all() and np.isfinite(m[~bad]).all(), (backend, name)


def test_linear_system_exponents_are_eigenvalue_real_parts():
    A = np.array([[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [0.0, 0.0, 0.3]])
    r = hj.lyapunov_batch(linear, np.array([[1.0, 0.0, 0.0]]), A, k=3, backend="native",
                          spec=hj.Benettin(dt=0.01, t_transient=0.0, t_measure=200.0, t_renorm=0.5, n_blocks=4))
    np.testing.assert_allclose(r.exponents[0], [0.3, -1.0, -1.0], atol=0.02)
    # RK4 at dt = 0.01 preserves volume to O(dt^4): 1e-8 relative here.
    assert r.exponents[0].sum() == pytest.approx(np.trace(A), rel=1e-7)


def test_lane_result_does_not_depend_on_batch_or_threads():
    L = 9
    p = hj.HeliParams(I_x=0.29, I_y=np.linspace(0.2, 0.3, L), I_z=0.236)
    y0 = np.tile(CHAOS_Y0, (L, 1))
    spec = hj.Benettin(dt=2e-3, t_transient=2.0, t_measure=4.0, t_renorm=0.1, n_blocks=4)
    both = hj.lyapunov_batch(hj.vector_field, y0, p, in_axes=hj.batch_axes(p), k=3, spec=spec, threads=2)
    one = hj.lyapunov_batch(hj.vector_field, y0, p, in_axes=hj.batch_axes(p), k=3, spec=spec, threads=1)
    for name in ("exponents", "stderr", "final_state", "block_norm", "max_abs"):
        np.testing.assert_array_equal(getattr(both, name), getattr(one, name), err_msg=name)
    # Lane 4 alone, with its parameters as constants rather than per-lane inputs.
    alone = hj.lyapunov_batch(hj.vector_field, y0[4:5], hj.HeliParams(I_x=0.29, I_y=float(p.I_y[4]), I_z=0.236),
                              k=3, spec=spec)
    np.testing.assert_array_equal(alone.final_state[0], both.final_state[4])
    np.testing.assert_array_equal(alone.exponents[0], both.exponents[4])


def test_full_spectrum_sums_to_divergence_native():
    p = hj.HeliParams(I_x=0.29, I_y=0.55, I_z=0.5)
    r = hj.lyapunov_batch(hj.vector_field, CHAOS_Y0[None], p, k=5, spec=HELI)
    assert r.exponents[0].sum() == pytest.approx(-2.0 / p.tau, rel=1e-6)


def test_unsupported_primitive_falls_back_to_xla():
    def odd(t, y, args):
        return -jax.lax.cumsum(y) * 0.1  # cumsum has no scalar transcription

    with pytest.warns(UserWarning, match="using XLA"):
        r = hj.lyapunov_batch(odd, np.ones((2, 3)), None, k=2, spec=SHORT)
    ref = hj.lyapunov_spectrum(odd, jnp.ones(3), None, k=2, dt=SHORT.dt, t_transient=SHORT.t_transient,
                               t_measure=SHORT.t_measure, t_renorm=SHORT.t_renorm, n_blocks=SHORT.n_blocks)
    np.testing.assert_allclose(r.exponents[0], ref.exponents, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="cannot compile this field.*cumsum"):
        hj.lyapunov_batch(odd, np.ones((2, 3)), None, k=2, spec=SHORT, backend="native")


def test_bad_batch_input_is_refused():
    with pytest.raises(ValueError, match="dtype"):
        hj.lyapunov_batch(lorenz, np.ones((1, 3)), (10.0, 28.0, 8 / 3), dtype="float16")
    with pytest.raises(ValueError, match="backend"):
        hj.lyapunov_batch(lorenz, np.ones((1, 3)), (10.0, 28.0, 8 / 3), backend="cuda")
    with pytest.raises(ValueError, match="lanes, n"):
        hj.lyapunov_batch(lorenz, np.ones(3), (10.0, 28.0, 8 / 3))


FULL = hj.Benettin(dt=2e-3, t_transient=200.0, t_measure=300.0, t_renorm=0.1, n_blocks=20, norm_dims=3)


@pytest.fixture(scope="module")
def exits():
    """A sink (Table 1 from the origin), a yaw run-away and a chaotic point; with and without early exits."""
    p = hj.HeliParams(I_y=np.array([0.34, 0.3, 0.233]), I_z=np.array([0.28, 0.3, 0.236]),
                      I_x=np.array([0.18, 0.29, 0.29]))
    y0 = np.zeros((3, 5))
    kw = dict(in_axes=hj.batch_axes(p), k=3, spec=FULL)
    early = hj.lyapunov_batch(hj.vector_field, y0, p, early_exit=hj.EarlyExit(), **kw)
    full = hj.lyapunov_batch(hj.vector_field, y0, p, **kw)
    return p, early, full


def test_sink_stops_with_eigenvalue_exponents_and_same_label(exits):
    p, early, full = exits
    assert early.exit[0] == _native.EXIT_SINK and full.exit[0] == 0
    E = early.final_state[0]
    p0 = hj.HeliParams()
    assert np.max(np.abs(np.asarray(hj.vector_field(0.0, jnp.asarray(E), p0)))) < 1e-8
    re = np.sort(np.linalg.eigvals(np.asarray(hj.jacobian(hj.vector_field, jnp.asarray(E), p0))).real)[::-1][:3]
    np.testing.assert_allclose(early.exponents[0], re, rtol=1e-10)
    # The full run's finite-time estimate tends to the same limit.
    np.testing.assert_allclose(full.exponents[0], re, atol=5 * np.max(full.stderr[0]) + 3 / FULL.t_measure)
    assert classify(early, FULL.t_measure)[0] == classify(full, FULL.t_measure)[0] == Regime.SINK


def test_runaway_stops_early_with_same_label(exits):
    _, early, full = exits
    assert early.exit[1] == _native.EXIT_UNBOUNDED
    assert FULL.n_blocks // 2 <= early.blocks_used[1] < FULL.n_blocks
    assert np.isnan(early.block_norm[1, early.blocks_used[1]:]).all()
    assert classify(early, FULL.t_measure)[1] == classify(full, FULL.t_measure)[1] == Regime.UNBOUNDED


def test_undecided_points_run_in_full(exits):
    _, early, full = exits
    assert early.exit[2] == 0 and early.blocks_used[2] == FULL.n_blocks
    np.testing.assert_array_equal(early.exponents[2], full.exponents[2])


def test_refilled_slots_give_each_lane_the_bits_it_gets_alone():
    """Lanes that stop at different times (sinks, run-aways, full runs) make room for the next ones in their
    slots: a lane's outputs are the same bits in any order, on 1 or 2 threads, and alone."""
    rng = np.random.default_rng(3)
    base = np.array([[0.34, 0.28, 0.18], [0.3, 0.3, 0.29], [0.233, 0.236, 0.29]])  # sink, run-away, chaos
    I = base[rng.integers(0, 3, 40)] * rng.uniform(0.97, 1.03, (40, 3))
    y0 = rng.uniform(-0.05, 0.05, (40, 5))

    def run(order, threads):
        p = hj.HeliParams(I_y=I[order, 0], I_z=I[order, 1], I_x=I[order, 2])
        return _native.run(hj.vector_field, FULL, y0[order], p, hj.batch_axes(p), k=3, sink_exit=True,
                           unbounded_exit=True, threads=threads)

    ref = run(np.arange(40), 2)
    # Stops spread over the run, so slots were refilled mid-run (blocks of 20 lanes on 8 slots).
    assert len(set(ref["exit"])) == 3 and len(np.unique(ref["t_end"])) > 5
    perm = rng.permutation(40)
    for got, order in ((run(perm, 2), perm), (run(perm[::-1].copy(), 1), perm[::-1])):
        for name in ("y", "blogs", "bnorm", "status", "vmax", "exit", "nblocks", "t_end", "bmean", "babs"):
            np.testing.assert_array_equal(got[name], ref[name][order], err_msg=name)
    for i in np.argsort(ref["t_end"])[[0, 20, 39]]:
        alone = run(np.array([i]), 1)
        for name in ("y", "blogs", "vmax", "t_end"):
            np.testing.assert_array_equal(alone[name][0], ref[name][i], err_msg=name)


def test_refilled_slots_keep_each_lanes_own_time_in_a_forced_field():
    """A forced, anti-damped oscillator: lanes escape at times spread by their growth rate g and their slots
    take the next lanes, which start at t = 0 beside lanes at later times; a lane's bits are those it gets alone."""
    def grow(t, y, g):
        return jnp.array([y[1], g * y[1] - y[0] + 0.3 * jnp.cos(1.2 * t)])

    g = np.random.default_rng(5).permutation(np.linspace(-0.2, 2.0, 30))
    spec = hj.Benettin(dt=0.01, t_transient=20.0, t_measure=40.0, t_renorm=0.5, n_blocks=4, max_norm=1e6)
    y0 = np.tile([0.1, 0.0], (30, 1))
    run = lambda idx, threads: _native.run(grow, spec, y0[idx], g[idx], 0, k=2, threads=threads)
    both = run(np.arange(30), 2)
    assert (both["status"] != 0).sum() > 10 and len(np.unique(both["t_end"])) > 10  # escapes spread in time
    for i in range(30):
        alone = run(np.array([i]), 1)
        for name in ("y", "blogs", "status", "t_end"):
            np.testing.assert_array_equal(alone[name][0], both[name][i], err_msg=name)


def test_diverged_lane_stops_and_reports_status():
    spec = hj.Benettin(dt=0.2, t_transient=50.0, t_measure=10.0, t_renorm=0.2, n_blocks=2)
    r = hj.lyapunov_batch(hj.vector_field, CHAOS_Y0[None], hj.HeliParams(I_z=0.01), k=2, spec=spec)
    assert r.status[0] in (hj.Status.NONFINITE, hj.Status.ESCAPED)
    assert np.isnan(r.exponents[0]).all()
    assert np.isfinite(r.final_state[0]).all()  # the last good state


@pytest.mark.slow  # a float32 kernel of its own, 15-17 s
def test_float32_agrees_with_float64_on_a_sink():
    p = hj.HeliParams()
    spec = hj.Benettin(dt=2e-3, t_transient=100.0, t_measure=100.0, t_renorm=0.1, n_blocks=10, norm_dims=3)
    r64 = hj.lyapunov_batch(hj.vector_field, np.zeros((1, 5)), p, k=2, spec=spec)
    r32 = hj.lyapunov_batch(hj.vector_field, np.zeros((1, 5)), p, k=2, spec=spec, dtype="float32")
    assert r32.exponents.dtype == np.float32
    err = np.hypot(r64.stderr[0], r32.stderr[0])
    assert np.all(np.abs(r32.exponents[0] - r64.exponents[0]) < 3 * err + 1e-3)
    assert classify(r32, spec.t_measure)[0] == classify(r64, spec.t_measure)[0] == Regime.SINK


def test_kernel_runaway_test_matches_regimes_growth():
    """The in-kernel run-away test (_lanes.runaway) decides as _regimes.growth on random block norms."""
    from helijax._native.lanes import runaway
    from helijax._analysis.regimes import DOMINANCE, Z_SIGMA, growth

    rng = np.random.default_rng(7)
    M, trials = 20, 600
    m = rng.integers(3, M + 1, trials)
    i = np.arange(M)
    # Trends that are linear, accelerating or saturating, under noise from none to overwhelming.
    shapes = np.stack([i, i**2 / M, np.sqrt(i + 1.0) * M**0.5, np.tanh(i / 3.0) * M])
    bn = (5.0 + rng.uniform(-1, 3, (trials, 1)) * shapes[np.arange(trials) % 4]
          + rng.uniform(0, 2, (trials, 1)) ** 3 * rng.standard_normal((trials, M)))
    bn[i[None, :] >= m[:, None]] = np.nan  # blocks not run (as after an early exit): growth leaves them out
    want = np.asarray(growth(bn, 0.37)[2])
    got = np.array([runaway(row, mm, Z_SIGMA, DOMINANCE, 0.5) for row, mm in zip(bn, m)])
    bad = np.flatnonzero(got != want)
    assert bad.size == 0, [(int(m[j]), bn[j, :m[j]].tolist()) for j in bad[:3]]
    assert min(want.sum(), (~want).sum()) > 100  # both outcomes were exercised


def test_lane_bits_do_not_depend_on_slot_in_chunk():
    """The same lanes shifted by 3 and reversed in the batch (other chunks, other slots): equal bits."""
    L = 11
    iy = np.linspace(0.2, 0.3, L)
    spec = hj.Benettin(dt=2e-3, t_transient=2.0, t_measure=4.0, t_renorm=0.1, n_blocks=4)

    def run(order):
        p = hj.HeliParams(I_x=0.29, I_y=iy[order], I_z=0.236)
        return hj.lyapunov_batch(hj.vector_field, np.tile(CHAOS_Y0, (len(order), 1)), p, in_axes=hj.batch_axes(p),
                                 k=3, spec=spec, threads=2)

    base = run(np.arange(L))
    shifted = run(np.concatenate([[0, 0, 0], np.arange(L)]))
    rev = run(np.arange(L)[::-1])
    for name in ("exponents", "final_state", "block_norm", "max_abs"):
        np.testing.assert_array_equal(getattr(shifted, name)[3:], getattr(base, name), err_msg=name)
        np.testing.assert_array_equal(getattr(rev, name)[::-1], getattr(base, name), err_msg=name)


def test_native_matches_reference_on_a_non_chaotic_run():
    """A periodic/sink run (no chaos to amplify rounding): native = XLA reference to ~1e-12."""
    spec = hj.Benettin(dt=2e-3, t_transient=2.0, t_measure=6.0, t_renorm=0.1, n_blocks=4)
    p = hj.HeliParams(k=18.0, t_on=2.0)  # Table 1, the tanh feedback on from t = 2 s: a stable hover
    y0 = np.array([0.05, -0.03, 0.1, -0.2, 0.3])
    ref = hj.lyapunov_spectrum(hj.vector_field, jnp.asarray(y0), p, k=3, dt=spec.dt, t_transient=spec.t_transient,
                               t_measure=spec.t_measure, t_renorm=spec.t_renorm, n_blocks=spec.n_blocks)
    nat = hj.lyapunov_batch(hj.vector_field, y0[None], p, k=3, spec=spec, backend="native")
    np.testing.assert_allclose(nat.exponents[0], ref.exponents, rtol=0, atol=1e-11)
    np.testing.assert_allclose(nat.final_state[0], ref.final_state, rtol=1e-12, atol=1e-13)


def test_kernel_cache_key_follows_template_and_math(monkeypatch):
    """A kernel's text (whose hash names its cache file) changes with _vecmath, _lanes and the template."""
    from helijax._native import lanes as _lanes
    from helijax._native import vecmath as _vecmath

    def source():
        return _native._driver_source(1, 1, "float64", [], [], ["v1 = (-y_0)", "y_0, = v1,"],
                                      ["v2 = (-q_0_0)", "y_0, q_0_0, = y_0, v2,"], ["fmax = abs(y_0)"])

    base = source()
    assert _native._file_hash(_vecmath) in base and _native._file_hash(_lanes) in base
    assert _native.TEMPLATE_VERSION in base
    real = _native._file_hash
    monkeypatch.setattr(_native, "_file_hash", lambda mod: "0" * 16 if mod is _vecmath else real(mod))
    assert source() != base
    monkeypatch.undo()
    monkeypatch.setattr(_native, "TEMPLATE_VERSION", "lanes-test")
    assert source() != base


_WIDTH_RUN = """
import hashlib, warnings
import numpy as np, jax.numpy as jnp
import helijax as hj
from helijax._native import kernel as _native
warnings.simplefilter("always")
bits = _native.vector_bits()
def duffing(t, y, w):  # chaotic (Ueda), forced: the per-slot time and vcos in the lane loop
    return jnp.stack([y[1], -0.3 * y[1] + y[0] - y[0] ** 3 + 0.5 * jnp.cos(w * t)])
spec = hj.Benettin(dt=0.01, t_transient=5.0, t_measure=40.0, t_renorm=0.5, n_blocks=4)
y0 = np.stack([np.linspace(-1.0, 1.0, 21), np.zeros(21)], 1)
r = hj.lyapunov_batch(duffing, y0, 1.2, k=2, spec=spec, backend="native")
out = (r.exponents, r.final_state, r.block_norm, r.status)
kern = next(iter(_native._built.values()))[0]
asm = "".join(kern.inspect_asm(sig) for sig in kern.signatures)
print(bits, "zmm" in asm, "ymm" in asm, _native.lane_width("float64"), float(r.exponents[:, 0].max()),
      hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in out)).hexdigest())
"""


@pytest.mark.slow  # tier 2 (README): three subprocesses with fresh kernel caches
def test_vector_width_is_reported_truly_and_does_not_change_the_bits(tmp_path):
    """The lane loops compile to the width vector_bits() reports (read off the kernel's assembly):
    512 bits on an AVX-512 CPU by default, 256 with HELIJAX_AVX512=0, and LLVM's own choice where
    numba's code generator came first; and every width gives the same bits, lane by lane."""
    import os
    import subprocess
    import sys

    import llvmlite.binding as llvm

    feats = llvm.get_host_cpu_features()
    has512 = bool(feats.get("avx512f")) and bool(feats.get("avx512dq"))
    cases = {"default": ({}, ""), "256": ({"HELIJAX_AVX512": "0"}, ""),
             "late": ({"HELIJAX_AVX512": "1"}, "import numba\nnumba.njit(lambda x: x)(1)\n")}
    procs = {}
    for name, (extra, first) in cases.items():
        env = {k: v for k, v in os.environ.items() if k not in ("HELIJAX_AVX512", "NUMBA_CPU_FEATURES",
                                                                 "NUMBA_CPU_NAME", "HELIJAX_LANES")}
        # Fresh caches: a kernel loaded from numba's cache has no assembly to read.
        env.update(extra, HELIJAX_CACHE_DIR=str(tmp_path / name), NUMBA_CACHE_DIR=str(tmp_path / name / "nb"))
        procs[name] = subprocess.Popen([sys.executable, "-c", first + _WIDTH_RUN], env=env, text=True,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    got = {}
    for name, p in procs.items():
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        bits, zmm, ymm, lanes, l1, digest = out.split()
        got[name] = dict(bits=int(bits), zmm=zmm == "True", ymm=ymm == "True", lanes=int(lanes), l1=float(l1),
                         digest=digest, warned="has no effect" in err)
    for name, g in got.items():
        assert g["zmm"] == (g["bits"] == 512), (name, g)  # what is reported is what numba compiles
        assert g["lanes"] == 2 * g["bits"] // 64
    assert got["default"]["bits"] == (512 if has512 else 256)
    assert got["256"]["bits"] == 256 and got["256"]["ymm"]
    # Too late to set: the width is LLVM's choice for this CPU, and a refused request says so.
    assert got["late"]["warned"] == (has512 and got["late"]["bits"] != 512)
    assert got["default"]["l1"] > 0.05  # chaotic: a last-bit difference would grow and show
    assert len({g["digest"] for g in got.values()}) == 1, got


def test_jacobian_tangents_multiply_each_column_by_the_nonzeros_of_j_only():
    """The native tangent field J(y) Q, J's columns by jvp along unit vectors, transcribed with the
    literal zeros and ones folded: one product per non-zero of J per column (here 4 of 9), and the
    values of jax.linearize's tangents to rounding."""
    import re

    from helijax._native import codegen as cg
    from helijax._tangent import tangent_field

    def f(t, y, args):
        return jnp.stack([y[1] * y[2], jnp.sin(y[0]), -args * y[2]])  # J: 4 non-zeros

    n, k = 3, 2
    g = _native.jacobian_tangent_field(f, n, "float64")
    sc = jax.ShapeDtypeStruct((), jnp.float64)
    with jax.ensure_compile_time_eval():
        jp = jax.make_jaxpr(g)(sc, (jax.ShapeDtypeStruct((n,), jnp.float64),
                                    jax.ShapeDtypeStruct((n, k), jnp.float64)), sc)
    em = cg.Emitter(fold_zeros=True)
    body = em.new_block()
    y_in, q_in = cg.names("y", (n,)), cg.names("q", (n, k))
    _, jq = cg.transcribe(em, jp.jaxpr, jp.consts, [np.array("t", dtype=object), y_in, q_in,
                                                      np.array("c", dtype=object)])
    products = [ln for ln in body if re.search(r"\* q_\d_\d\)|\(q_\d_\d \*", ln)]
    assert len(products) == 4 * k, body

    rng = np.random.default_rng(1)
    y, Q, c = rng.normal(size=n), rng.normal(size=(n, k)), 0.7
    env = {"np": np, "math": __import__("math"), "F": np.float64, "t": 0.0, "c": c}
    env.update({f"y_{i}": y[i] for i in range(n)})
    env.update({f"q_{i}_{j}": Q[i, j] for i in range(n) for j in range(k)})
    for line in em.prelude + body:
        exec(line, env)
    got = np.array([[env[jq[i, j]] for j in range(k)] for i in range(n)])
    want = tangent_field(f)(0.0, (jnp.asarray(y), jnp.asarray(Q)), c)[1]
    np.testing.assert_allclose(got, np.asarray(want), rtol=1e-15, atol=1e-15)
