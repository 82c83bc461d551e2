"""The model of Eq. 12/16: Table 1, derived thrusts, validation, identities, Eq. 5."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._model import TABLE1


def test_defaults_are_table1_with_4N_tail_thrust():
    p = hj.HeliParams()
    for name, (value, _, _) in TABLE1.items():
        assert float(getattr(p, name)) == value, name
    assert float(p.T_m) == pytest.approx(8.2 * 9.78)
    assert float(p.T_t) == 4.0
    # Eq. 9 by hand: Q = C T^1.5 + D.
    assert float(p.Q_m) == pytest.approx(0.004452 * (8.2 * 9.78) ** 1.5 + 0.6304, rel=1e-14)
    assert float(p.Q_t) == pytest.approx(0.005066 * 4.0**1.5 + 0.008488, rel=1e-14)


def test_thrust_rules():
    trim = hj.HeliParams(T_t="trim")
    assert float(trim.T_t) == pytest.approx(float(trim.Q_m) / 0.91)  # Eq. 13
    ut = hj.HeliParams(u_t=0.5)
    assert float(ut.T_t) == pytest.approx(18.46 * 0.5 + 4.22)  # Eq. 10
    um = hj.HeliParams(u_m=0.1)
    assert float(um.T_m) == pytest.approx(80.44 * 0.1 + 88.48)
    # T_m = m g follows m, also through replace().
    heavy = hj.HeliParams().replace(m=10.0)
    assert float(heavy.T_m) == pytest.approx(97.8)
    assert float(hj.HeliParams(T_m=70.0).replace(m=10.0).T_m) == 70.0
    assert hj.HeliParams(T_t="trim").replace(I_x=0.2).tail_rule == "trim"


@pytest.mark.parametrize(
    "kwargs, culprit",
    [
        (dict(I_x=0.0), "I_x"),
        (dict(I_y=-0.3), "I_y"),
        (dict(m=-1.0), "'m'"),
        (dict(tau=0.0), "tau"),
        (dict(K_beta=float("nan")), "K_beta"),
        (dict(I_xx=0.3), "did you mean 'I_x'"),
        (dict(T_t="trimm"), "T_t"),
        (dict(T_t=4.0, u_t=0.1), "T_t"),
        (dict(channel="u_yaw"), "channel"),
        (dict(k="big"), "'k'"),
    ],
)
def test_invalid_parameters_name_the_culprit(kwargs, culprit):
    with pytest.raises(ValueError, match=culprit):
        hj.HeliParams(**kwargs)


def test_divergence_is_minus_two_over_tau_everywhere():
    """Eq. 14: the trace of the Jacobian is -2/tau at any state (k = 0)."""
    rng = np.random.default_rng(1)
    for tau in (0.1, 0.05, 0.3):
        p = hj.HeliParams(tau=tau, I_y=0.5)
        for y in rng.normal(scale=[50, 50, 50, 3, 3], size=(20, 5)):
            tr = float(jnp.trace(hj.jacobian(hj.vector_field, y, p)))
            assert tr == pytest.approx(-2.0 / tau, rel=1e-13, abs=1e-12)


def test_control_enters_only_its_channel_after_t_on():
    p = hj.HeliParams(k=7.0, beta=10.0, t_on=200.0)
    y = jnp.array([1.0, 2.0, 3.0, 0.2, -0.1])
    off = hj.vector_field(100.0, y, p)
    on = hj.vector_field(250.0, y, p)
    u = -7.0 * np.tanh(10.0 * 0.2)
    np.testing.assert_allclose(on - off, [0, 0, 0, 4.2 * u, 0], atol=1e-14)
    lat = hj.HeliParams(k=7.0, channel="u_lat", sensor="b")
    d = hj.vector_field(0.0, y, lat) - hj.vector_field(0.0, y, hj.HeliParams())
    np.testing.assert_allclose(d, [0, 0, 0, 0, 4.2 * -7.0 * np.tanh(-1.0)], atol=1e-14)


def test_vector_field_matches_eq12_by_hand():
    p = hj.HeliParams()
    wx, wy, wz, a, b = 1.5, -2.0, 3.0, 0.3, -0.2
    T_m, Q_m, T_t, Q_t = 8.2 * 9.78, float(p.Q_m), 4.0, float(p.Q_t)
    k = 52 + (-0.235) * T_m
    expect = [
        ((0.34 - 0.28) * wy * wz + k * np.sin(b) - Q_m * np.sin(a) * np.cos(b) - 0.08 * T_t) / 0.18,
        ((0.28 - 0.18) * wx * wz + k * np.sin(a) + Q_m * np.sin(b) * np.cos(a) - Q_t) / 0.34,
        ((0.18 - 0.34) * wx * wy - Q_m * np.cos(a) * np.cos(b) + 0.91 * T_t) / 0.28,
        -wy - a / 0.1 + 3.629 * b,
        -wx - b / 0.1 + 3.993 * a,
    ]
    np.testing.assert_allclose(hj.vector_field(0.0, jnp.array([wx, wy, wz, a, b]), p), expect, rtol=1e-13)


def test_jit_and_vmap_over_params_and_state():
    Iy = jnp.linspace(0.1, 0.9, 7)
    ps = hj.HeliParams(I_y=Iy)
    ys = jnp.ones((7, 5))
    batched = jax.jit(jax.vmap(hj.vector_field, in_axes=(None, 0, hj.batch_axes(ps))))(0.0, ys, ps)
    for i in range(7):
        single = hj.vector_field(0.0, ys[i], hj.HeliParams(I_y=float(Iy[i])))
        np.testing.assert_allclose(batched[i], single, rtol=1e-14)


def _rotation(e):
    """Eq. 4: body-to-NED rotation for ZYX Euler angles."""
    phi, th, psi = e
    s, c = np.sin, np.cos
    return np.array([
        [c(th) * c(psi), s(phi) * s(th) * c(psi) - c(phi) * s(psi), c(phi) * s(th) * c(psi) + s(phi) * s(psi)],
        [c(th) * s(psi), s(phi) * s(th) * s(psi) + c(phi) * c(psi), c(phi) * s(th) * s(psi) - s(phi) * c(psi)],
        [-s(th), s(phi) * c(th), c(phi) * c(th)],
    ])


def test_euler_rates_are_the_kinematics_of_eq4():
    """Eq. 5 is the exact kinematics of Eq. 4: dR/dt = R [omega]_x."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        e = rng.uniform([-1, -1, -3], [1, 1, 3])
        w = rng.normal(size=3)
        de = np.asarray(hj.euler_rates(jnp.asarray(e), jnp.asarray(w)))
        h = 1e-6
        dR = (_rotation(e + h * de) - _rotation(e - h * de)) / (2 * h)
        wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        np.testing.assert_allclose(dR, _rotation(e) @ wx, atol=1e-8)
