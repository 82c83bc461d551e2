"""Regimes re-decided by the Floquet multipliers (helijax._bifurcation.floquet), from a sweep-like run.

The three slow-cycle points of issue 22, (I_y, I_z) = (0.1, 0.2), (0.1, 0.25) and (0.15, 0.25) at
I_x = 0.29, are labelled quasi-periodic by the exponents after the Fig. 6c map's run (dt 2e-3,
500 s + 500 s from the origin, k = 3); each has an attracting cycle with a complex pair at
|mu| ~ 0.996-0.998 (tests/test_cycles.py finds them from a 1000 s transient too).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._bifurcation.floquet import MARGIN_FLOOR, floquet_outputs, redecide
from helijax._bifurcation.shooting import CycleError, CycleStatus

R = hj.Regime
SLOW = [(0.1, 0.2), (0.1, 0.25), (0.15, 0.25)]
#: Fig. 6d's d1 (chaotic from the origin) and d4 (the stable hover E1).
OTHERS = [(0.239, 0.238), (0.55, 0.5)]


@pytest.fixture(scope="module")
def run():
    pts = SLOW + OTHERS
    p = hj.HeliParams(I_x=0.29, I_y=jnp.array([a for a, _ in pts]), I_z=jnp.array([b for _, b in pts]))
    r = hj.lyapunov_batch(hj.vector_field, np.zeros((len(pts), 5)), p, in_axes=hj.batch_axes(p), k=3,
                          spec=hj.Benettin(dt=2e-3, t_transient=500.0, t_measure=500.0, norm_dims=3))
    reg = np.asarray(hj.classify(r))
    out = floquet_outputs(hj.vector_field, r.final_state, p, reg, in_axes=hj.batch_axes(p))
    return p, r, reg, out


# Tier 2: the fixture's 1000 s helicopter run (26 s); tier 1 covers floquet_outputs through the sweep in tests/test_floquet_sweep.py and the rule in test_the_rule_on_multipliers_given_by_hand.
@pytest.mark.slow
def test_the_three_slow_cycles_are_re_decided_periodic(run):
    _, r, reg, out = run
    assert list(reg[:3]) == [R.QUASI_PERIODIC] * 3  # what the exponents say (issue 22)
    assert list(out["regime"][:3]) == [R.PERIODIC] * 3
    assert list(out["floquet_status"][:3]) == [CycleStatus.CONVERGED] * 3
    assert (out["floquet_trivial_error"][:3] < 1e-9).all()
    mu = out["floquet_max_abs"][:3]
    assert ((0.99 < mu) & (mu < 1 - MARGIN_FLOOR)).all()  # slow: a complex pair near the unit circle
    assert ((out["floquet_angle"][:3] > 0.1) & (out["floquet_angle"][:3] < np.pi - 0.1)).all()
    # -T / ln|mu|: a hundred seconds and more, the slow beat that the exponents' window cannot resolve.
    tc = out["cycle_convergence_time"][:3]
    assert np.allclose(tc, -out["floquet_period"][:3] / np.log(mu)) and (tc > 50).all()
    # The cycle's attraction rate ln|mu| / T is the orbit's L2, within the exponents' zero band.
    l2 = np.log(mu) / out["floquet_period"][:3]
    assert (np.abs(l2 - np.asarray(r.exponents)[:3, 1]) < 3 * np.asarray(r.stderr)[:3, 1] + 3 / 500).all()


# Tier 2: the fixture's 1000 s helicopter run (26 s); tier 1 covers floquet_outputs through the sweep in tests/test_floquet_sweep.py and the rule in test_the_rule_on_multipliers_given_by_hand.
@pytest.mark.slow
def test_a_chaotic_lane_and_a_sink_are_left_alone(run):
    _, _, reg, out = run
    assert list(reg[3:]) == [R.CHAOTIC, R.SINK]
    assert list(out["regime"][3:]) == [R.CHAOTIC, R.SINK]
    assert list(out["floquet_status"][3:]) == [-1, -1]
    for k in ("floquet_period", "floquet_max_abs", "floquet_angle", "cycle_convergence_time"):
        assert np.isnan(out[k][3:]).all(), k


# Tier 2: the fixture's 1000 s helicopter run (26 s); tier 1 covers floquet_outputs through the sweep in tests/test_floquet_sweep.py and the rule in test_the_rule_on_multipliers_given_by_hand.
@pytest.mark.slow
def test_the_result_of_a_lane_does_not_depend_on_its_batch(run):
    p, r, reg, out = run
    one = floquet_outputs(hj.vector_field, np.asarray(r.final_state)[1:2],
                          hj.HeliParams(I_x=0.29, I_y=SLOW[1][0], I_z=SLOW[1][1]), reg[1:2])
    assert abs(one["floquet_period"][0] - out["floquet_period"][1]) < 1e-12
    assert abs(one["floquet_max_abs"][0] - out["floquet_max_abs"][1]) < 1e-10
    # Asking for one lane only examines that lane.
    some = floquet_outputs(hj.vector_field, r.final_state, p, reg, in_axes=hj.batch_axes(p), lanes=[1])
    assert list(some["floquet_status"] >= 0) == [False, True, False, False, False]


def test_the_rule_on_multipliers_given_by_hand():
    """Attracting -> periodic; unstable through a complex pair -> quasi-periodic with two base frequencies
    (or the label already), else undetermined; real-unstable, marginal or no cycle -> the label kept."""
    c = 1.01 * np.exp(0.7j)
    mu = np.array([[1, 0.9, 0.5, 0.1], [1, c, np.conj(c), 0.1], [1, c, np.conj(c), 0.1], [1, c, np.conj(c), 0.1],
                   [1, -1.5, 0.3, 0.1], [1, 1 - MARGIN_FLOOR / 2, 0.3, 0.1], [np.nan] * 4], complex)
    reg = np.array([R.QUASI_PERIODIC, R.QUASI_PERIODIC, R.UNDETERMINED, R.PERIODIC, R.UNDETERMINED,
                    R.QUASI_PERIODIC, R.UNDETERMINED])
    two = int(hj.EvidenceFlag.EXAMINED | hj.EvidenceFlag.TWO_BASE)
    ev = np.array([0, 0, two, 0, 0, 0, 0])
    st = np.array([0, 0, 0, 0, 0, 0, CycleStatus.NEWTON_FAILED])
    new, verdict = redecide(reg, st, mu, np.full(7, 1e-12), ev)
    assert list(new) == [R.PERIODIC, R.QUASI_PERIODIC, R.QUASI_PERIODIC, R.UNDETERMINED, R.UNDETERMINED,
                         R.QUASI_PERIODIC, R.UNDETERMINED]
    assert list(verdict) == [1, 2, 2, 2, 3, 4, 0]
    # The margin grows with the trivial multiplier's error: 0.9999 is not "inside" when that error is 1e-4.
    new, verdict = redecide(reg[:1], st[:1], np.array([[1, 0.9999, 0.5, 0.1]]), np.array([1e-4]))
    assert verdict[0] == 4 and new[0] == R.QUASI_PERIODIC


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_bad_input_gets_a_one_line_error():
    p = hj.HeliParams(I_x=0.29, I_y=jnp.array([0.1, 0.1]), I_z=jnp.array([0.2, 0.25]))
    ax = hj.batch_axes(p)
    y = np.zeros((2, 5))
    reg = np.array([R.QUASI_PERIODIC, R.PERIODIC])
    for kwargs, words in (
            (dict(final_states=np.zeros(5)), "final_states must be (lanes, n)"),
            (dict(regime=reg[:1]), "regime must have one code per lane"),
            (dict(regime=np.array([2, 42])), "not a Regime code"),
            (dict(regime=np.array([0.5, 1.0])), "integer codes"),
            (dict(evidence=np.zeros(3, int)), "evidence must have one code per lane"),
            (dict(lanes=[0, 2]), "lanes must be 1-D integer indices in [0, 2)"),
            (dict(h_max=-1.0), "h_max must be a positive"),
            (dict(steps=0), "steps must be a positive integer"),
            (dict(tool=1e-9), "unknown setting 'tool'"),
            (dict(in_axes=[0]), "in_axes does not match args"),
            (dict(args=hj.HeliParams(I_x=0.29, I_y=jnp.array([0.1, 0.1, 0.2]))), "not (2, ...) lanes")):
        kw = {**dict(final_states=y, args=p, regime=reg, in_axes=ax), **kwargs}
        with pytest.raises(CycleError) as e:
            floquet_outputs(hj.vector_field, kw.pop("final_states"), kw.pop("args"), kw.pop("regime"), **kw)
        assert words in one_line(e), (kwargs, one_line(e))
    assert issubclass(CycleError, ValueError) and issubclass(CycleError, hj.HelijaxError)
