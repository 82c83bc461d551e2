"""Cycles: shooting, Floquet multipliers and their bifurcations, against exact cases and published values.

References:
* the Hopf normal form: the cycle r^2 = mu, period 2 pi / w, nontrivial
  multiplier exp(-4 pi mu / w) (exact);
* Rössler (a = b = 0.2, c = 5.7): the period-1 orbit of ChaosBook's table,
  http://cns.physics.gatech.edu/ChaosBook/extras/simon/Roessler.html
  (T = 5.88108845586, multipliers 1, -2.403953527, ~0);
* Rössler (a = b = 0.2): the first period doubling at c ~ 2.83;
* the electronic oscillator of AUTO's demo ``tor`` (Freire et al.), as
  perturbed in MatCont's manual (``torBPC``, z' = y + eps, eps = 0.001):
  from its Hopf point the cycle branch has a fold at nu = -0.5844928
  (T = 8.411855), a Neimark-Sacker point at nu = -0.5957506 (T = 8.861103)
  and a period doubling at nu = -0.6146817 (T = 9.256846), MatCont 6p11
  manual, "Continuation of torus bifurcation".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._bifurcation.cycle_branches import continue_cycle, load_cycle_branches, save_cycle_branches
from helijax._bifurcation.shooting import CycleError, CycleStatus, _flow, find_cycle, find_cycles
from helijax._bifurcation.continuation import _as_arrays, continue_equilibrium
from helijax._tangent import rk4_step


def hopf_nf(t, y, a):
    x, z = y[0], y[1]
    r2 = x * x + z * z
    return jnp.stack([a["mu"] * x - a["w"] * z - x * r2, a["w"] * x + a["mu"] * z - z * r2])


def rossler(t, y, p):
    return jnp.stack([-y[1] - y[2], y[0] + p["a"] * y[1], p["b"] + y[2] * (y[0] - p["c"])])


def tor(t, u, p):
    x, y, z = u[0], u[1], u[2]
    return jnp.stack([(-(p["beta"] + p["nu"]) * x + p["beta"] * y - p["a3"] * x ** 3 + p["b3"] * (y - x) ** 3) / p["r"],
                      p["beta"] * x - (p["beta"] + p["gamma"]) * y - z - p["b3"] * (y - x) ** 3,
                      y + p["eps"]])


TOR = dict(beta=0.5, gamma=-0.6, r=0.6, a3=0.32858, b3=0.93358, nu=-0.9, eps=0.001)


def settle(f, p, y0, t_end, dt=1e-2):
    """The state after a transient of plain RK4 steps."""
    n = int(round(t_end / dt))
    a = _as_arrays(p)
    return np.asarray(jax.jit(lambda y: jax.lax.fori_loop(0, n, lambda i, y: rk4_step(f, 0.0, y, a, dt), y))(
        jnp.asarray(y0, float)))


# ---------------------------------------------------------------------------
# Exact cases
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("mu,w", [(0.5, 1.0), (0.1, 2.0), (0.02, 3.0)])
def test_hopf_normal_form_cycle_is_exact(mu, w):
    c = find_cycle(hopf_nf, [1.05 * np.sqrt(mu), 0.0], {"mu": mu, "w": w})
    assert c.status == CycleStatus.CONVERGED
    assert abs(c.period - 2 * np.pi / w) < 1e-9 * (2 * np.pi / w)
    assert abs(c.multipliers[1] - np.exp(-4 * np.pi * mu / w)) < 1e-9
    assert abs(c.multipliers[0] - 1) < 1e-10 and c.trivial_error < 1e-10
    assert abs(np.linalg.norm(c.state) - np.sqrt(mu)) < 1e-9  # the cycle r^2 = mu
    # -T / ln|mu| = 1 / (2 mu): the radial relaxation time of r' = r (mu - r^2).
    assert c.stable and abs(c.convergence_time - 1 / (2 * mu)) < 1e-7 / mu


def test_cycle_branch_from_a_hopf_point_follows_the_normal_form():
    """From continue_equilibrium's Hopf event: r^2 = mu, T = 2 pi / w and mu_2 = exp(-4 pi mu / w) along the branch."""
    w = 1.5
    b = continue_equilibrium(hopf_nf, [0.0, 0.0], {"mu": -0.2, "w": w}, "mu", (-0.2, 0.3))
    (hopf,) = [e for e in b.events if e.kind == "hopf"]
    cb = continue_cycle(hopf_nf, hopf, {"mu": hopf.parameter, "w": w}, "mu", (-0.2, 0.3), amplitude=0.05)
    assert cb.end == "span" and len(cb) > 10
    mu = np.asarray(cb.params)
    assert mu.min() > 0 and mu.max() > 0.25  # supercritical: the cycles exist for mu > 0
    assert np.max(np.abs(np.sum(cb.states ** 2, axis=1) - mu)) < 1e-8
    assert np.max(np.abs(cb.periods - 2 * np.pi / w)) < 1e-8
    assert np.max(np.abs(cb.multipliers[:, 1] - np.exp(-4 * np.pi * mu / w))) < 1e-8
    assert cb.stable.all() and cb.events == ()


# Tier 2: 11 s; tier 1 covers NS detection in test_tor_oscillator_fold_ns_and_pd_match_matcont.
@pytest.mark.slow
def test_an_analytic_neimark_sacker_point():
    """A circle of radius 1 turning at w1, with Hopf normal-form dynamics (nu + i w2) across it: multipliers
    exp((nu +- i w2) 2 pi / w1) exactly; continued in nu, a Neimark-Sacker point at nu = 0 with angle 2 pi w2 / w1."""
    w1, w2 = 1.0, 0.3

    def torus(t, y, p):
        rho = jnp.sqrt(y[0] ** 2 + y[1] ** 2)
        u, v = rho - 1.0, y[2]
        s = u * u + v * v
        du = p["nu"] * u - w2 * v - s * u
        dv = w2 * u + p["nu"] * v - s * v
        return jnp.stack([du * y[0] / rho - w1 * y[1], du * y[1] / rho + w1 * y[0], dv])

    c = find_cycle(torus, [1.0, 0.0, 0.0], {"nu": -0.1}, period_guess=6.0)
    T = 2 * np.pi / w1
    assert abs(c.period - T) < 1e-9
    exact = np.exp((-0.1 + 1j * w2) * T)
    assert np.max(np.abs(np.sort_complex(c.multipliers[1:]) - np.sort_complex([exact, np.conj(exact)]))) < 1e-9
    cb = continue_cycle(torus, c, {"nu": -0.1}, "nu", (-0.1, 0.1))
    (ns,) = [e for e in cb.events if e.kind == "neimark_sacker"]
    assert ns.refined and abs(ns.parameter) < 1e-9
    assert abs(ns.angle - 2 * np.pi * w2 / w1) < 1e-9
    assert np.allclose(np.abs(ns.multipliers), 1.0, atol=1e-9)
    st = np.asarray(cb.stable)
    assert st[np.asarray(cb.params) < -1e-3].all() and not st[np.asarray(cb.params) > 1e-3].any()


# ---------------------------------------------------------------------------
# Rössler
# ---------------------------------------------------------------------------

def test_rossler_unstable_period_one_orbit_matches_chaosbook():
    p = {"a": 0.2, "b": 0.2, "c": 5.7}
    c = find_cycle(rossler, [0.0, 6.09176831742, 1.29973195919], p, steps=2000)
    assert c.status == CycleStatus.CONVERGED
    assert abs(c.period - 5.88108845586) < 1e-8
    assert abs(c.multipliers[1] - (-2.403953527)) < 1e-7
    assert abs(c.multipliers[2]) < 1e-8 and not c.stable
    # Multiple shooting finds the same orbit.
    c4 = find_cycle(rossler, [0.0, 6.09176831742, 1.29973195919], p, steps=2000, segments=4)
    assert abs(c4.period - c.period) < 1e-10 and abs(c4.multipliers[1] - c.multipliers[1]) < 1e-8


def test_rossler_first_period_doubling_and_the_switch_to_period_two():
    p = {"a": 0.2, "b": 0.2, "c": 2.5}
    y = settle(rossler, p, [1.0, 1.0, 1.0], 300.0)
    c = find_cycle(rossler, y, p)
    assert c.stable
    b = continue_cycle(rossler, c, p, "c", (2.5, 3.2))
    pds = [e for e in b.events if e.kind == "period_doubling"]
    assert len(pds) == 1 and pds[0].refined
    pd = pds[0]
    assert abs(pd.parameter - 2.83) < 5e-3  # the literature's c ~ 2.83
    assert np.min(np.abs(pd.multipliers[1:] + 1)) < 1e-8
    st, cs = np.asarray(b.stable), np.asarray(b.params)
    assert st[cs < pd.parameter - 1e-3].all() and not st[cs > pd.parameter + 1e-3].any()
    # Independently of the continuation: just past the PD point the attractor closes after two turns.
    q = {**p, "c": pd.parameter + 0.02}
    y = settle(rossler, q, [1.0, 1.0, 1.0], 600.0)
    c2 = find_cycle(rossler, y, q, period_guess=2 * pd.period)
    assert c2.stable and abs(c2.period / pd.period - 2) < 0.01
    # Branch switching onto the doubled cycle: period 2 T*, and not the period-1 cycle traversed twice.
    b2 = continue_cycle(rossler, pd, p, "c", (2.5, 4.0))
    assert b2.end == "span" and len(b2) > 10
    assert abs(b2.periods[0] / pd.period - 2) < 0.01
    k = int(np.argmin(np.abs(np.asarray(b2.params) - q["c"])))
    assert abs(b2.params[k] - q["c"]) < 0.01 and b2.stable[k]
    half = _flow(rossler, 0.0, _as_arrays({**p, "c": b2.params[k]}), jnp.asarray(b2.states[k]), b2.periods[k] / 2, 1000)
    assert np.linalg.norm(np.asarray(half) - b2.states[k]) > 0.05
    # The doubled cycle's own period doubling (P2 -> P4) lies further up the cascade.
    (pd2,) = [e for e in b2.events if e.kind == "period_doubling"]
    assert 3.5 < pd2.parameter < 4.1 and abs(pd2.period / (2 * pd.period) - 1) < 0.05


# ---------------------------------------------------------------------------
# A published Neimark-Sacker point
# ---------------------------------------------------------------------------

def test_tor_oscillator_fold_ns_and_pd_match_matcont(tmp_path):
    b = continue_equilibrium(tor, [0.00125, -0.001, 0.00052502], TOR, "nu", (-0.9, -0.5))
    (hopf,) = [e for e in b.events if e.kind == "hopf"]
    cb = continue_cycle(tor, hopf, {**TOR, "nu": hopf.parameter}, "nu", (-0.65, -0.55), max_steps=300)
    kinds = [e.kind for e in cb.events]
    assert kinds == ["fold", "neimark_sacker", "period_doubling"], kinds
    fold, ns, pd = cb.events
    for e, nu, T in ((fold, -0.5844928, 8.411855), (ns, -0.5957506, 8.861103), (pd, -0.6146817, 9.256846)):
        assert e.refined
        assert abs(e.parameter - nu) < 1e-6, (e.kind, e.parameter)
        assert abs(e.period - T) < 2e-6, (e.kind, e.period)
    cpair = ns.multipliers[1:][np.abs(ns.multipliers[1:].imag) > 1e-6]
    assert len(cpair) == 2 and np.allclose(np.abs(cpair), 1.0, atol=1e-8)
    assert 0 < ns.angle < np.pi and abs(ns.angle - abs(np.angle(cpair[0]))) < 1e-12
    # HDF5 round trip.
    path = str(tmp_path / "cycles.h5")
    save_cycle_branches(path, [cb], attrs={"system": "tor"})
    (back,) = load_cycle_branches(path)
    assert back.parameter == "nu" and back.end == cb.end and len(back) == len(cb)
    for name in ("params", "states", "periods", "multipliers", "stable", "residual"):
        assert np.array_equal(np.asarray(getattr(back, name)), np.asarray(getattr(cb, name))), name
    assert [e.describe() for e in back.events] == [e.describe() for e in cb.events]


# ---------------------------------------------------------------------------
# The helicopter
# ---------------------------------------------------------------------------

# Tier 2: 1000 s transients at three inertias (13 s); tier 1 covers the helicopter's cycles in test_helicopter_cycles_batched_over_inertias_match_single_lanes.
@pytest.mark.slow
@pytest.mark.parametrize("I_y,I_z", [(0.1, 0.2), (0.1, 0.25), (0.15, 0.25)])
def test_helicopter_slow_cycles_are_attracting_cycles(I_y, I_z):
    p = hj.HeliParams(I_x=0.29, I_y=I_y, I_z=I_z)
    y1 = settle(hj.vector_field, p, np.zeros(5), 1000.0, dt=2e-3)  # the transient from the origin
    y2 = settle(hj.vector_field, p, y1, 2.4680, dt=2e-3)  # a later point of the same orbit
    c1 = find_cycle(hj.vector_field, y1, p)
    c2 = find_cycle(hj.vector_field, y2, p)
    c3 = find_cycle(hj.vector_field, y1, p, steps=2000)
    for c in (c1, c2, c3):
        assert c.status == CycleStatus.CONVERGED and c.trivial_error < 1e-9
    assert abs(c2.period / c1.period - 1) < 1e-4 and abs(c3.period / c1.period - 1) < 1e-4
    assert c1.stable and c2.stable and c3.stable
    assert 0.99 < c1.max_multiplier < 1.0  # a complex pair close to the unit circle: the slow beat of issue 22
    # A true cycle of all five states, omega_z included (not a relative cycle): ten periods bring it back.
    y = np.asarray(_flow(hj.vector_field, 0.0, _as_arrays(p), jnp.asarray(c1.state), 10 * c1.period, 10000))
    assert np.max(np.abs(y - c1.state)) < 1e-6


def test_helicopter_cycles_batched_over_inertias_match_single_lanes():
    pts = [(0.1, 0.2), (0.1, 0.25), (0.15, 0.25)]
    Y = np.stack([settle(hj.vector_field, hj.HeliParams(I_x=0.29, I_y=a, I_z=b), np.zeros(5), 1000.0, dt=2e-3)
                  for a, b in pts])
    p = hj.HeliParams(I_x=0.29, I_y=jnp.array([a for a, _ in pts]), I_z=jnp.array([b for _, b in pts]))
    c = find_cycles(hj.vector_field, Y, p, in_axes=hj.batch_axes(p))
    assert (c.status == CycleStatus.CONVERGED).all() and c.stable.all()
    for i, (a, b) in enumerate(pts):
        one = find_cycle(hj.vector_field, Y[i], hj.HeliParams(I_x=0.29, I_y=a, I_z=b))
        assert abs(one.period - c.period[i]) < 1e-12 * one.period
        assert np.max(np.abs(one.multipliers - c.multipliers[i])) < 1e-10


# ---------------------------------------------------------------------------
# Batches and bad input
# ---------------------------------------------------------------------------

def test_find_cycles_gives_a_status_per_lane_and_never_raises():
    mus = np.array([0.5, 0.1, -0.5, 0.3])
    y0 = np.array([[0.75, 0.0], [0.33, 0.0], [0.3, 0.0], [0.0, 0.0]])  # cycle, cycle, spiral sink, equilibrium
    c = find_cycles(hopf_nf, y0, {"mu": jnp.asarray(mus), "w": 1.0}, in_axes={"mu": 0, "w": None})
    assert list(c.status) == [CycleStatus.CONVERGED, CycleStatus.CONVERGED, CycleStatus.NO_RETURN,
                              CycleStatus.EQUILIBRIUM]
    assert np.allclose(c.period[:2], 2 * np.pi, rtol=1e-9)
    assert np.allclose(c.multipliers[:2, 1], np.exp(-4 * np.pi * mus[:2]), atol=1e-9)
    assert np.isnan(c.period[2:]).all() and not c.stable[2:].any()
    one = find_cycle(hopf_nf, y0[1], {"mu": 0.1, "w": 1.0})
    assert abs(one.period - c.period[1]) < 1e-12  # a lane's result does not depend on its batch
    # A period guess near three periods finds the cycle traversed three times: flagged, never CONVERGED.
    r = find_cycles(hopf_nf, y0[:1], {"mu": 0.5, "w": 1.0}, period_guess=19.0)
    assert r.status[0] == CycleStatus.MULTIPLE and np.isnan(r.period[0])
    # A guess far from any multiple of the period runs away instead of returning a wrong cycle.
    r = find_cycles(hopf_nf, y0[:1], {"mu": 0.5, "w": 1.0}, period_guess=1.0)
    assert r.status[0] in (CycleStatus.PERIOD_RUNAWAY, CycleStatus.NEWTON_FAILED)


@pytest.mark.parametrize("backend", ["native", "xla"])
def test_both_newton_backends_find_the_exact_and_the_published_cycles(backend):
    # Native: the host Newton on the native variational flow (helijax._native.flow); XLA: the vmapped loop.
    mus = np.array([0.5, 0.1, 0.02])
    y0 = np.stack([1.05 * np.sqrt(mus), np.zeros(3)], axis=1)
    c = find_cycles(hopf_nf, y0, {"mu": jnp.asarray(mus), "w": 1.0}, in_axes={"mu": 0, "w": None},
                    period_guess=6.0, backend=backend)
    assert (c.status == CycleStatus.CONVERGED).all()
    assert np.allclose(c.period, 2 * np.pi, rtol=1e-9, atol=0)
    assert np.allclose(c.multipliers[:, 1], np.exp(-4 * np.pi * mus), rtol=0, atol=1e-9)
    r = find_cycles(rossler, [[0.0, 6.09176831742, 1.29973195919]], {"a": 0.2, "b": 0.2, "c": 5.7},
                    period_guess=5.9, steps=2000, backend=backend)
    assert r.status[0] == CycleStatus.CONVERGED
    assert abs(r.period[0] - 5.88108845586) < 1e-8 and abs(r.multipliers[0, 1] - (-2.403953527)) < 1e-7
    # The statuses of the failures: three traversals, a guess far from any multiple, an equilibrium.
    bad = find_cycles(hopf_nf, [[0.75, 0.0], [0.75, 0.0], [0.0, 0.0]], {"mu": 0.5, "w": 1.0},
                      period_guess=np.array([19.0, 1.0, 6.0]), backend=backend)
    assert bad.status[0] == CycleStatus.MULTIPLE and bad.status[2] == CycleStatus.EQUILIBRIUM
    assert bad.status[1] in (CycleStatus.PERIOD_RUNAWAY, CycleStatus.NEWTON_FAILED)


def test_a_field_the_native_code_cannot_transcribe_falls_back_to_xla_with_a_warning():
    def sorted_hopf(t, y, a):  # sort: a primitive the transcription does not cover
        return hopf_nf(t, y, a) + 0.0 * jnp.sort(y)[0]

    with pytest.warns(UserWarning, match="native backend unavailable"):
        c = find_cycles(sorted_hopf, [[0.75, 0.0]], {"mu": 0.5, "w": 1.0}, period_guess=6.0)
    assert c.status[0] == CycleStatus.CONVERGED and abs(c.period[0] - 2 * np.pi) < 1e-9
    with pytest.raises(CycleError, match="backend 'native' cannot compile this field") as e:
        find_cycles(sorted_hopf, [[0.75, 0.0]], {"mu": 0.5, "w": 1.0}, period_guess=6.0, backend="native")
    assert "\n" not in str(e.value)


def test_the_native_newton_agrees_with_xla_to_rounding_on_helicopter_cycles():
    pts = [(0.1, 0.2), (0.1, 0.25), (0.15, 0.25)]
    Y = np.stack([settle(hj.vector_field, hj.HeliParams(I_x=0.29, I_y=a, I_z=b), np.zeros(5), 1000.0, dt=2e-3)
                  for a, b in pts])
    p = hj.HeliParams(I_x=0.29, I_y=jnp.array([a for a, _ in pts]), I_z=jnp.array([b for _, b in pts]))
    guess = find_cycles(hj.vector_field, Y, p, in_axes=hj.batch_axes(p), backend="xla").period
    n, x = (find_cycles(hj.vector_field, Y, p, in_axes=hj.batch_axes(p), period_guess=guess, steps=512,
                        backend=b) for b in ("native", "xla"))
    assert (n.status == CycleStatus.CONVERGED).all() and (x.status == CycleStatus.CONVERGED).all()
    assert np.max(np.abs(n.period / x.period - 1)) < 1e-11
    assert np.max(np.abs(n.multipliers - x.multipliers)) < 1e-9
    assert (n.iterations == x.iterations).all()


def test_the_native_variational_flow_is_the_jacobian_of_the_discrete_flow():
    from helijax._native.flow import variational_flow

    p = _as_arrays({"a": 0.2, "b": 0.2, "c": 5.7})
    X = np.array([[0.0, 6.09, 1.3], [1.0, -2.0, 0.1]])
    T = np.array([5.9, 2.5])
    Y, Jx, JT = variational_flow(rossler, X, T, p, None, t=0.0, steps=300)
    for i in range(2):
        z = jnp.concatenate([jnp.asarray(X[i]), jnp.asarray(T[i])[None]])
        J = np.asarray(jax.jacfwd(lambda z: _flow(rossler, 0.0, p, z[:3], z[3], 300))(z))
        ref = np.asarray(_flow(rossler, 0.0, p, jnp.asarray(X[i]), T[i], 300))
        assert np.max(np.abs(Y[i] - ref)) < 1e-12 * (1 + np.max(np.abs(ref)))
        assert np.max(np.abs(Jx[i] - J[:, :3])) < 1e-11 * (1 + np.max(np.abs(J)))
        assert np.max(np.abs(JT[i] - J[:, 3])) < 1e-11 * (1 + np.max(np.abs(J)))


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_bad_input_gets_a_one_line_error():
    a = {"mu": 0.5, "w": 1.0}
    with pytest.raises(CycleError) as e:
        find_cycle(hopf_nf, [0.7, 0.0], a, period_guess=-1.0)
    assert "period_guess" in one_line(e)
    with pytest.raises(CycleError) as e:
        find_cycles(hopf_nf, [[0.7, 0.0]], a, period_guess=0.0)
    assert "period_guess" in one_line(e)
    with pytest.raises(CycleError) as e:
        find_cycle(hopf_nf, [0.0, 0.0], a)
    assert "equilibrium" in one_line(e)
    with pytest.raises(CycleError) as e:  # the native Newton needs a period per lane
        find_cycles(hopf_nf, [[0.7, 0.0]], a, backend="native")
    assert "backend 'native'" in one_line(e)
    with pytest.raises(CycleError) as e:  # a spiral sink: no cycle anywhere near
        find_cycle(hopf_nf, [0.3, 0.0], {"mu": -0.5, "w": 1.0})
    assert "no cycle near y0" in one_line(e)
    c = find_cycle(hopf_nf, [0.7, 0.0], a)
    with pytest.raises(CycleError) as e:
        continue_cycle(hopf_nf, c, a, "muu", (0.5, 1.0))
    assert "unknown parameter 'muu'" in one_line(e) and "did you mean 'mu'" in one_line(e)
    with pytest.raises(CycleError) as e:
        find_cycle(hopf_nf, [0.7, 0.0], a, stepz=100)
    assert "unknown setting 'stepz'" in one_line(e)
    with pytest.raises(CycleError) as e:
        find_cycle(hopf_nf, [0.7, 0.0], a, steps=1001, segments=2)
    assert "multiple of segments" in one_line(e)
    with pytest.raises(CycleError) as e:
        continue_cycle(hopf_nf, c, a, "mu", (0.5, 0.5))
    assert "span" in one_line(e)


# ---------------------------------------------------------------------------
# The continuations' native corrector (helijax._bifurcation.native_system)
# ---------------------------------------------------------------------------

def test_the_native_shooting_system_gives_xlas_jacobian_in_states_period_and_parameter():
    """The native lanes' shooting system against XLA's jacfwd: exact in the states and the period, d/dp by
    central differences (about 1e-10 relative)."""
    from helijax._bifurcation import native_system
    from helijax._bifurcation.shooting import _system

    p = _as_arrays({"a": 0.2, "b": 0.2, "c": 5.7})
    x, T, f_ref = np.array([0.0, 6.09, 1.3]), 5.9, np.array([1.0, 0.5, -0.2])
    G, A, M = native_system.shooting(rossler, 0.0, ("c",), p, x, T, np.array([5.7]), np.array([0.1]), x, f_ref, 300)
    Gx, Ax, Mx, _ = _system(rossler, 0.0, "c", p, jnp.asarray(x)[None], jnp.asarray(T), jnp.asarray(5.7),
                            jnp.asarray(x), jnp.asarray(f_ref), 300)
    scale = 1 + np.max(np.abs(np.asarray(Ax)))
    assert np.max(np.abs(G - np.asarray(Gx))) < 1e-12 * scale
    assert np.max(np.abs(A[:, :-1] - np.asarray(Ax)[:, :-1])) < 1e-11 * scale
    assert np.max(np.abs(A[:, -1] - np.asarray(Ax)[:, -1])) < 1e-8 * scale
    assert np.max(np.abs(M - np.asarray(Mx))) < 1e-11 * scale


@pytest.mark.parametrize("backend", ["native", "xla"])
def test_a_cycle_branch_on_either_corrector_follows_the_normal_form(backend):
    """The Hopf normal form's branch, as above, on each corrector: the same exact values."""
    w = 1.5
    c = find_cycle(hopf_nf, [np.sqrt(0.05), 0.0], {"mu": 0.05, "w": w})
    cb = continue_cycle(hopf_nf, c, {"mu": 0.05, "w": w}, "mu", (0.05, 0.3), backend=backend)
    mu = np.asarray(cb.params)
    assert cb.end == "span" and len(cb) > 5 and mu.max() > 0.29
    assert np.max(np.abs(np.sum(cb.states ** 2, axis=1) - mu)) < 1e-8
    assert np.max(np.abs(cb.multipliers[:, 1] - np.exp(-4 * np.pi * mu / w))) < 1e-8


def test_the_continuations_backend_gets_a_one_line_error_and_falls_back_like_find_cycles():
    c = find_cycle(hopf_nf, [np.sqrt(0.05), 0.0], {"mu": 0.05, "w": 1.5})
    with pytest.raises(CycleError, match="backend must be one of") as e:
        continue_cycle(hopf_nf, c, {"mu": 0.05, "w": 1.5}, "mu", (0.05, 0.3), backend="gpu")
    assert "\n" not in str(e.value)
    with pytest.raises(CycleError, match="single shooting") as e:
        continue_cycle(hopf_nf, c, {"mu": 0.05, "w": 1.5}, "mu", (0.05, 0.3), backend="native",
                       spec=hj.Shooting(segments=2))
    assert "\n" not in str(e.value)

    def sorted_hopf(t, y, a):  # sort: a primitive the transcription does not cover
        return hopf_nf(t, y, a) + 0.0 * jnp.sort(y)[0]

    with pytest.warns(UserWarning, match="native backend unavailable"):
        cb = continue_cycle(sorted_hopf, c, {"mu": 0.05, "w": 1.5}, "mu", (0.05, 0.1), max_steps=3)
    assert len(cb) >= 2
    with pytest.raises(CycleError, match="backend 'native' cannot compile this field"):
        continue_cycle(sorted_hopf, c, {"mu": 0.05, "w": 1.5}, "mu", (0.05, 0.1), backend="native")
