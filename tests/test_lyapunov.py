"""Benettin/QR Lyapunov spectra: analytic cases, literature values, identities, convergence."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._status import Status
from conftest import CHAOS_Y0, SEC34


def linear(t, y, A):
    return A @ y


def test_linear_system_exponents_are_real_parts_of_eigenvalues():
    # A non-normal matrix with a complex pair: exponents are -0.5, -0.5, -2 exactly.
    A = jnp.array([[-0.5, 3.0, 1.0], [-3.0, -0.5, 2.0], [0.0, 0.0, -2.0]])
    r = hj.lyapunov_spectrum(linear, jnp.ones(3), A, dt=0.01, t_transient=0.0, t_measure=400.0, t_renorm=0.5)
    expect = np.sort(np.linalg.eigvals(np.asarray(A)).real)[::-1]
    # Finite-time error is O(1/T) from the initial frame and the rotation of the pair.
    np.testing.assert_allclose(r.exponents, expect, atol=0.01)
    # The sum is log det of the RK4 map: exact up to RK4's O((h |lambda|)^5) per step.
    assert float(jnp.sum(r.exponents)) == pytest.approx(np.trace(np.asarray(A)), rel=1e-7)


def test_linear_real_spectrum_converges_tightly():
    A = jnp.diag(jnp.array([0.3, -1.0, -4.0])) + jnp.triu(jnp.ones((3, 3)), 1)
    # y0 = 0: the tangent dynamics of a linear field do not depend on y, and the
    # state stays bounded (y = e^{0.3 t} would correctly be flagged as escaped).
    r = hj.lyapunov_spectrum(linear, jnp.zeros(3), A, k=2, dt=0.01, t_transient=0.0, t_measure=1000.0, t_renorm=0.2)
    np.testing.assert_allclose(r.exponents, [0.3, -1.0], atol=0.005)
    assert r.exponents.shape == (2,)


def lorenz(t, y, args):
    s, rho, b = args
    return jnp.stack([s * (y[1] - y[0]), y[0] * (rho - y[2]) - y[1], y[0] * y[1] - b * y[2]])


def test_lorenz_literature_values():
    """Lorenz (10, 28, 8/3): 0.9056, 0, -14.5723 (Sprott, Chaos and Time-Series Analysis)."""
    r = hj.lyapunov_spectrum(lorenz, jnp.array([1.0, 1.0, 1.0]), (10.0, 28.0, 8 / 3), dt=0.005,
                             t_transient=100.0, t_measure=2000.0, t_renorm=0.1)
    lam = np.asarray(r.exponents)
    assert lam[0] == pytest.approx(0.9056, rel=0.02)
    assert abs(lam[1]) < 0.01
    assert lam[2] == pytest.approx(-14.5723, rel=0.02)
    assert float(np.sum(lam)) == pytest.approx(-(10 + 1 + 8 / 3), rel=1e-6)
    # Kaplan-Yorke: 2 + (L1 + L2) / |L3| ~ 2.06.
    assert float(r.kaplan_yorke) == pytest.approx(2 + (lam[0] + lam[1]) / abs(lam[2]), rel=1e-12)
    assert 2.05 < float(r.kaplan_yorke) < 2.07
    assert np.all(np.asarray(r.stderr) > 0) and np.all(np.asarray(r.stderr) < 0.02)


@pytest.mark.parametrize(
    "params, y0",
    [
        (hj.HeliParams(), np.zeros(5)),  # sink E1
        (hj.HeliParams(), CHAOS_Y0),  # chaos near E2
        (hj.HeliParams(I_y=0.55, I_z=0.5, I_x=0.29), np.zeros(5)),  # Fig. 6d point 4
        (hj.HeliParams(tau=0.05), CHAOS_Y0),  # another divergence
    ],
)
def test_full_spectrum_sums_to_divergence(params, y0):
    """Eq. 14: the divergence is -2/tau everywhere, so sum(L) = -2/tau exactly."""
    r = hj.lyapunov_spectrum(hj.vector_field, y0, params, t_transient=20.0, t_measure=100.0)
    assert int(r.status) == Status.OK
    assert float(jnp.sum(r.exponents)) == pytest.approx(-2.0 / float(params.tau), rel=1e-6)


def test_table1_sink_and_chaos():
    p = hj.HeliParams()
    sink = hj.lyapunov_spectrum(hj.vector_field, np.zeros(5), p)
    assert float(sink.exponents[0]) < 0
    # The orbit converged to E1: the exponents tend to its eigenvalues' real parts.
    E1 = hj.find_equilibria(p, n_starts=256).states[0]
    np.testing.assert_allclose(sink.final_state, E1, atol=1e-8)
    re = np.sort(np.linalg.eigvals(np.asarray(hj.jacobian(hj.vector_field, E1, p))).real)[::-1]
    np.testing.assert_allclose(sink.exponents, re, atol=4 * float(np.max(sink.stderr)))
    chaos = hj.lyapunov_spectrum(hj.vector_field, CHAOS_Y0, p)
    assert float(chaos.exponents[0]) > 0.5
    assert abs(float(chaos.exponents[1])) < 0.05
    # L1 + L2 + L3 > 0 here (L3 ~ -0.7), so the Kaplan-Yorke dimension exceeds 3.
    lam = np.asarray(chaos.exponents)
    assert lam[:3].sum() > 0 > lam[:4].sum()
    assert float(chaos.kaplan_yorke) == pytest.approx(3 + lam[:3].sum() / abs(lam[3]), rel=1e-12)


def test_step_halving_moves_exponents_less_than_their_errors():
    """At the default dt, dt/2 changes the spectrum by < 2 standard errors (chaos), < 1e-6 (sink).

    Two chaotic runs at different steps are independent samples of the
    attractor, so their difference is compared with the combined error
    sqrt(se_1^2 + se_2^2) of the two estimates.
    """
    p = hj.HeliParams()
    dt = hj.Benettin.dt
    kw = dict(t_transient=100.0, t_measure=500.0)
    a = hj.lyapunov_spectrum(hj.vector_field, CHAOS_Y0, p, dt=dt, **kw)
    b = hj.lyapunov_spectrum(hj.vector_field, CHAOS_Y0, p, dt=dt / 2, **kw)
    err = np.hypot(a.stderr, b.stderr)
    assert np.all(np.abs(np.asarray(a.exponents - b.exponents)) < 2 * err)
    s1 = hj.lyapunov_spectrum(hj.vector_field, np.zeros(5), p, dt=dt, **kw)
    s2 = hj.lyapunov_spectrum(hj.vector_field, np.zeros(5), p, dt=dt / 2, **kw)
    assert float(jnp.max(jnp.abs(s1.exponents - s2.exponents))) < 1e-6


# Tier 2: 15 s at three steps; tier 1 keeps test_diverging_step_is_flagged_not_raised and the step-halving test.
@pytest.mark.slow
def test_too_large_a_step_is_visibly_wrong():
    """The documented reason for the default: RK4 at dt = 0.01 biases L1 on the chaotic orbit.

    An ensemble of 8 starts on the attractor (benchmarks/step_convergence.py
    does 32) separates the step bias from the statistical error of one run.
    """
    p = hj.HeliParams()
    traj = hj.simulate(p, CHAOS_Y0, 400.0, saveat=np.linspace(300.0, 400.0, 8), solver="dopri8")
    run = lambda dt: jax.vmap(lambda y: hj.lyapunov_spectrum(hj.vector_field, y, p, dt=dt, t_transient=20.0,
                                                              t_measure=200.0))(traj.ys)
    coarse, fine = run(0.01), run(0.001)
    l1c, l1f = np.asarray(coarse.exponents[:, 0]), np.asarray(fine.exponents[:, 0])
    sem = np.hypot(l1c.std(ddof=1), l1f.std(ddof=1)) / np.sqrt(len(l1c))
    assert l1f.mean() - l1c.mean() > 3 * sem


def test_blow_up_gives_nan_and_flag_per_lane_under_vmap():
    def riccati(t, y, c):  # y' = c y^2 blows up at t = 1 / (c y0) for c > 0
        return c * y**2

    cs = jnp.array([-1.0, 1.0])
    r = jax.vmap(lambda c: hj.lyapunov_spectrum(riccati, jnp.array([1.0]), c, dt=0.01, t_transient=0.0,
                                                t_measure=20.0, t_renorm=0.1, max_norm=1e6))(cs)
    assert int(r.status[0]) == Status.OK and np.isfinite(r.exponents[0, 0])
    assert int(r.status[1]) in (Status.ESCAPED, Status.NONFINITE)
    assert np.isnan(r.exponents[1, 0]) and np.isnan(r.kaplan_yorke[1])
    # The failed lane keeps its last good state.
    assert np.all(np.isfinite(r.final_state[1]))


def test_diverging_step_is_flagged_not_raised():
    r = hj.lyapunov_spectrum(hj.vector_field, CHAOS_Y0, hj.HeliParams(), dt=0.5, t_transient=0.0,
                             t_measure=100.0, t_renorm=0.5)
    assert int(r.status) != Status.OK
    assert np.all(np.isnan(r.exponents))


def test_kaplan_yorke_formula():
    assert float(hj.kaplan_yorke(jnp.array([-0.1, -1.0]))) == 0.0
    assert float(hj.kaplan_yorke(jnp.array([1.0, 0.0, -2.0]))) == pytest.approx(2.5)
    assert float(hj.kaplan_yorke(jnp.array([1.0, -0.5, -1.0]))) == pytest.approx(2.5)
    assert float(hj.kaplan_yorke(jnp.array([0.5, 0.1]))) == 2.0  # lower bound only


@pytest.mark.parametrize(
    "kwargs, culprit",
    [
        (dict(dt=0.0), "dt"),
        (dict(dt=-1e-3), "dt"),
        (dict(t_measure=float("nan")), "t_measure"),
        (dict(t_transient=-1.0), "t_transient"),
        (dict(t_renorm=0.1005, round_times=False), "t_renorm"),
        (dict(t_measure=501.0, round_times=False), "t_measure"),  # 5010 renorms, not a multiple of 20 blocks
        (dict(t_measure=-1.0), "t_measure"),  # a negative time is refused, not rounded
        (dict(k=6), "k must be"),
        (dict(k=0), "k must be"),
    ],
)
def test_bad_settings_raise_before_compute(kwargs, culprit):
    with pytest.raises(ValueError, match=culprit):
        hj.lyapunov_spectrum(hj.vector_field, np.zeros(5), hj.HeliParams(), **kwargs)


def test_times_off_the_step_grid_are_used_rounded_by_default():
    """What round_times=False refuses is accepted by default: rounded to whole steps and blocks, and recorded."""
    for kwargs, what in ((dict(t_renorm=0.1005), "t_renorm 0.1005 rounded to 0.1"),
                         (dict(t_measure=501.0), "t_measure 501 rounded to 500")):
        with pytest.warns(UserWarning, match=what):
            r = hj.lyapunov_spectrum(hj.vector_field, np.zeros(5), hj.HeliParams(), k=2, t_transient=0.0, **kwargs)
        assert what in r.benettin.note and r.benettin.t_measure == 500.0


# Tier 2: 6 s; tier 1 covers the control field in tests/test_native.py (the tanh feedback case) and tests/test_model.py.
@pytest.mark.slow
def test_controlled_orbits_of_sect5():
    """Sect. 5 / Fig. 7, with Eq. 19 on from t = 0 and starts on each attractor.

    (Which attractor a chaotic orbit reaches when the control switches on is
    a lottery over its chaotic phase; test_regimes runs that ensemble.)
    k = 7: a point of the periodic orbit reached from the chaos (taken from a
    t_on = 200.6 s run) stays on it: L1 = 0 within its error, L2 < 0.
    k = 18: from the paper's E3 (sign of a corrected) the orbit converges to
    E3 and the exponents tend to the real parts of its eigenvalues.
    """
    p7 = hj.HeliParams(**SEC34, k=7.0, beta=10.0)
    on_orbit = [0.3576, 195.2294, -22.1232, -19.6378, -7.9889]
    r = hj.lyapunov_spectrum(hj.vector_field, on_orbit, p7, k=2, t_transient=100.0, t_measure=200.0)
    assert abs(float(r.exponents[0])) < 3 * float(r.stderr[0]) + 3 / 200.0
    assert float(r.exponents[1]) < -0.2
    p18 = p7.replace(k=18.0)
    r = hj.lyapunov_spectrum(hj.vector_field, [-62.8409, -0.0513, -0.3039, 0.0308, 6.2964], p18, k=2,
                             t_transient=100.0, t_measure=100.0)
    E3 = [-62.8409, -0.0518, -0.3016, 0.0308, 6.2964]  # computed E3; see test_equilibria
    np.testing.assert_allclose(r.final_state, E3, atol=1e-4)
    re = np.sort(np.linalg.eigvals(np.asarray(hj.jacobian(hj.vector_field, r.final_state, p18))).real)[::-1]
    np.testing.assert_allclose(r.exponents, re[:2], atol=4 * float(np.max(r.stderr)) + 0.01)
