"""Regime classification on known cases of the paper's model, and its tolerances."""

import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._analysis.regimes import C_BIAS, Z_SIGMA, growth, zero_band
from helijax._sweep import TileRunner
from conftest import CHAOS_Y0, SEC34

R = hj.Regime


def run_point(params: dict, y0, **settings):
    """The sweep kernel on one point (a one-point axis over I_x carries the params)."""
    params = dict(params)
    ix = params.pop("I_x", 0.18)
    spec = hj.SweepSpec("one", axes=(hj.Axis.of("I_x", [ix]),), params=params, y0=tuple(y0), **settings)
    return {k: v[0] for k, v in TileRunner(spec)(np.array([0])).items()}


def test_sink_table1_from_origin():
    out = run_point({}, np.zeros(5), k=2)
    assert R(int(out["regime"])) == R.SINK
    assert out["lyapunov"][0] < 0


def test_chaotic_near_E2():
    out = run_point({}, CHAOS_Y0, k=3)
    assert R(int(out["regime"])) == R.CHAOTIC


@pytest.mark.slow  # XLA runs of 600 s, 28 s; tier 1 checks the controlled attractors in test_lyapunov
def test_k7_control_tames_the_chaos_from_the_chaotic_state(tmp_path):
    """Fig. 7a-c: Sect. 3.4 inertias, chaos from ~166 s, Eq. 19 with k = 7 switched on.

    Where the orbit lands depends on the chaotic state at the switch-on time,
    and even on which of two mirror-image sides of the attractor the orbit
    from the origin took, a choice seeded by rounding (the native and XLA
    backends take different sides: the XLA run lands mostly on the periodic
    orbit, the native run on a sink). What holds either way is the paper's
    point: none stays chaotic, and the outcome is a sink or a periodic orbit.

    The free orbit from the origin is itself a rounding lottery: with the
    SIMD native kernel (its own sin/cos, <= 1 ulp from libm) it leaves the
    chaotic transient for a periodic orbit before 400 s (L1 = 0.013 +- 0.015),
    while XLA's stays chaotic (L1 = 0.52). Both runs here therefore use one
    arithmetic, XLA's, so that "chaotic without the feedback, tamed with it"
    is a statement about one orbit. The ensemble version of this claim, with
    fractions and intervals, is issue 10's.
    """
    spec = hj.SweepSpec("k7", axes=(hj.Axis.linspace("t_on", 200.0, 205.0, 8),),
                        params={**SEC34, "k": 7.0, "beta": 10.0}, k=3, t_transient=400.0, t_measure=200.0,
                        backend="xla")
    hj.run_sweep(spec, str(tmp_path / "k7.h5"), progress=False)
    regimes = hj.load(str(tmp_path / "k7.h5")).regime.values
    assert set(regimes.tolist()) <= {R.PERIODIC, R.SINK}
    # Without the feedback the same orbit is chaotic over the same window.
    free = hj.lyapunov_batch(hj.vector_field, np.zeros((1, 5)), hj.HeliParams(**SEC34), k=3,
                             spec=spec.benettin(), backend="xla")
    assert free.exponents[0, 0] > 0.3


def test_unbounded_yaw_spin_up_with_equal_inertias():
    """I_x = I_y = I_z: the gyroscopic terms vanish, so (omega_x, omega_y, a, b) obey a
    closed 4-D system that settles at (a*, b*), and omega_z then grows exactly
    linearly at c = (l_t T_t - Q_m cos a* cos b*) / I_z: an unbounded spin-up with
    no equilibrium of Eq. 12. Its exponents (L1 = 0 along omega_z, the rest < 0)
    alone would read as a periodic orbit.
    """
    params = {"I_x": 0.28, "I_y": 0.28, "I_z": 0.28}
    p = hj.HeliParams(**params)
    tr = hj.simulate(p, np.zeros(5), 700.0, saveat=np.linspace(200.0, 700.0, 51), solver="dopri8")
    wz = np.asarray(tr.component("omega_z"))
    a, b = np.asarray(tr.component("a"))[-1], np.asarray(tr.component("b"))[-1]
    c = (0.91 * 4.0 - float(p.Q_m) * np.cos(a) * np.cos(b)) / 0.28
    slope, icpt = np.polyfit(np.asarray(tr.ts), wz, 1)
    assert slope == pytest.approx(c, rel=1e-6)
    assert np.max(np.abs(wz - (slope * np.asarray(tr.ts) + icpt))) < 1e-6 * np.max(np.abs(wz))
    assert abs(c) > 0.1  # a real drift: |omega_z| grows by > 50 rad/s over the run
    assert len(hj.find_equilibria(p, n_starts=1024)) == 0
    out = run_point(params, np.zeros(5), k=2)
    assert R(int(out["regime"])) == R.UNBOUNDED
    assert float(out["omega_growth"]) == pytest.approx(abs(c), rel=1e-3)
    lam, se = out["lyapunov"], out["lyapunov_stderr"]
    band = zero_band(se, 500.0)
    assert abs(lam[0]) <= band[0] and lam[1] < -band[1]  # the exponents alone: "periodic"


def test_unbounded_trimmed_tail_thrust():
    """T_t = Q_m / l_t (Eq. 13) trims only at a = b = 0; the flapping angles settle
    off zero, so omega_z creeps up (~2.4e-3 rad/s^2) with L1 slightly below zero."""
    out = run_point({"T_t": "trim"}, np.zeros(5), k=2)
    assert R(int(out["regime"])) == R.UNBOUNDED
    assert 1e-3 < float(out["omega_growth"]) < 1e-2
    # "L1 slightly below zero": negative, and small beside the spin-up's scale (a plain L1 < 0 test says "sink").
    l1 = float(out["lyapunov"][0])
    assert -0.05 < l1 < 0.0, l1


def test_diverged_with_a_step_far_too_large():
    out = run_point({}, CHAOS_Y0, k=2, dt=0.5, t_transient=0.0, t_measure=100.0, t_renorm=0.5, refine=0)
    assert R(int(out["regime"])) == R.DIVERGED
    assert int(out["status"]) != hj.Status.OK


def test_diverged_points_are_recomputed_at_a_finer_step(tmp_path):
    """A sweep retries a diverged point at dt/4, dt/16 and records the step it used."""
    spec = hj.SweepSpec("fine", axes=(hj.Axis.of("I_z", [0.005, 0.28]),), k=2, dt=0.02, t_transient=10.0,
                        t_measure=20.0, t_renorm=0.2)
    path = str(tmp_path / "f.h5")
    hj.run_sweep(spec, path, progress=False)
    ds = hj.load(path)
    assert ds.dt.values[1] == 0.02  # Table 1 inertias: fine at the coarse step
    assert ds.dt.values[0] == 0.02 / 16 and int(ds.status.values[0]) == hj.Status.OK  # dt/4 diverges too
    coarse = hj.lyapunov_spectrum(hj.vector_field, np.zeros(5), hj.HeliParams(I_z=0.005), k=2, dt=0.02,
                                  t_transient=10.0, t_measure=20.0, t_renorm=0.2)
    assert int(coarse.status) != hj.Status.OK  # ... where the coarse step alone diverges
    # The stored values are those of the batch engine at the refined step.
    fine = hj.lyapunov_batch(hj.vector_field, np.zeros((1, 5)), hj.HeliParams(I_z=0.005), k=2,
                             spec=spec.benettin(2), early_exit=hj.EarlyExit())
    assert spec.benettin(2).dt == ds.dt.values[0]
    np.testing.assert_array_equal(ds.lyapunov.values[0], fine.exponents[0])


def test_zero_band_comes_from_errors_and_run_length():
    se = jnp.array([0.01, 0.0])
    np.testing.assert_allclose(zero_band(se, 500.0), [Z_SIGMA * 0.01 + C_BIAS / 500.0, C_BIAS / 500.0])


def test_growth_detects_sustained_trends_only():
    t_block = 25.0
    t = (np.arange(20) + 0.5) * t_block
    rng = np.random.default_rng(0)
    linear = 30.0 + 0.5 * t + rng.normal(scale=0.5, size=20)
    noisy_flat = 30.0 + rng.normal(scale=5.0, size=20)
    saturating = 30.0 + 100.0 * (1 - np.exp(-t / 60.0))  # settles onto an attractor
    # An accelerating spin-up, as at (I_y, I_z) = (0.975, 1.0) of Fig. 6c (|omega| 24 -> 38
    # over 500 s): a straight line misfits its curvature by more than a tenth of its rise.
    accelerating = 24.0 + 14.0 * (t / t[-1]) ** 3 + rng.normal(scale=0.01, size=20)
    _, _, unb = growth(jnp.asarray(np.stack([linear, noisy_flat, saturating, accelerating])), t_block)
    assert unb.tolist() == [True, False, False, True]
    # Blocks not run (NaN, an early exit) are left out: the first half alone still decides.
    half = np.where(np.arange(20) < 10, linear, np.nan)
    assert bool(growth(jnp.asarray(half[None]), t_block)[2][0])
