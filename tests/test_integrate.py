"""Trajectories: solver agreement, Euler angles, vmap with per-lane status."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._status import Status
from conftest import CHAOS_Y0


def test_solvers_agree_and_origin_converges_to_E1():
    p = hj.HeliParams()
    ref = hj.simulate(p, np.zeros(5), 20.0, saveat=21, solver="dopri8", rtol=1e-12, atol=1e-12)
    for solver, kw in (("tsit5", {}), ("dopri5", {}), ("rk4", dict(dt=1e-3))):
        tr = hj.simulate(p, np.zeros(5), 20.0, saveat=21, solver=solver, **kw)
        assert int(tr.status) == Status.OK
        np.testing.assert_allclose(tr.ys, ref.ys, atol=1e-6)
    end = hj.simulate(p, np.zeros(5), 60.0, saveat=2, solver="dopri8")
    E1 = hj.find_equilibria(p, n_starts=256).states[0]
    np.testing.assert_allclose(end.ys[-1], E1, atol=1e-6)


def test_rk4_is_fourth_order():
    p = hj.HeliParams()
    ref = hj.simulate(p, CHAOS_Y0, 1.0, saveat=2, solver="dopri8", rtol=1e-13, atol=1e-13).ys[-1]
    errs = [float(jnp.max(jnp.abs(hj.simulate(p, CHAOS_Y0, 1.0, saveat=2, solver="rk4", dt=h).ys[-1] - ref)))
            for h in (4e-3, 2e-3)]
    assert 12 < errs[0] / errs[1] < 20  # 2^4 = 16


def test_euler_angles_follow_yaw_spin():
    """Sect. 3.2: at E1 the body spins at omega_z ~ -29.5 rad/s; psi tracks it, phi and theta stay small."""
    p = hj.HeliParams()
    tr = hj.simulate(p, np.zeros(5), 60.0, saveat=np.linspace(50.0, 60.0, 201), euler=True)
    assert tr.names[-3:] == ("phi", "theta", "psi")
    psi = np.asarray(tr.component("psi"))
    rate = np.polyfit(np.asarray(tr.ts), psi, 1)[0]
    assert rate == pytest.approx(float(np.mean(np.asarray(tr.component("omega_z")))), rel=0.01)
    assert np.max(np.abs(np.asarray(tr.component("phi")))) < 0.5
    assert np.max(np.abs(np.asarray(tr.component("theta")))) < 0.5


def test_vmap_reports_failed_lanes_without_raising():
    p = hj.HeliParams()
    y0s = jnp.stack([jnp.zeros(5), jnp.asarray(CHAOS_Y0)])
    tr = jax.vmap(lambda y: hj.simulate(p, y, 10.0, saveat=3, solver="rk4", dt=0.2))(y0s)
    assert tr.status.tolist() == [Status.OK, Status.NONFINITE]
    assert np.all(np.isfinite(tr.ys[0])) and np.all(np.isnan(tr.ys[1, -1]))
    short = jax.vmap(lambda y: hj.simulate(p, y, 10.0, saveat=3, max_steps=20))(y0s)
    assert short.status.tolist() == [Status.MAX_STEPS, Status.MAX_STEPS]


def test_vmap_over_parameters():
    ps = hj.HeliParams(I_z=jnp.array([0.2, 0.28, 0.4]))
    tr = jax.vmap(lambda q: hj.simulate(q, jnp.zeros(5), 5.0, saveat=2), in_axes=(hj.batch_axes(ps),))(ps)
    one = hj.simulate(hj.HeliParams(I_z=0.4), jnp.zeros(5), 5.0, saveat=2)
    np.testing.assert_allclose(tr.ys[2], one.ys, rtol=1e-10)


@pytest.mark.parametrize(
    "kwargs, culprit",
    [
        (dict(solver="euler"), "solver"),
        (dict(solver="rk4"), "dt"),
        (dict(t1=-1.0), "t1"),
        (dict(saveat=1), "saveat"),
        (dict(rtol=0.0), "rtol"),
    ],
)
def test_bad_arguments(kwargs, culprit):
    args = dict(t1=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=culprit):
        hj.simulate(hj.HeliParams(), np.zeros(5), **args)
