"""Equilibria E1, E2 (Sect. 3.2) and E3 (Sect. 5) from generic Newton starts, checked
against the paper's printed values and against exact identities.

Printed values are compared to their printed digits wherever they are
self-consistent. "Self-consistent" is checked, not assumed: a printed state
rounded to d decimals can leave a residual |f(E)| of at most |J| * 0.5e-d
(to first order); a larger residual means the printed digits are not those
of an equilibrium. Where the paper is inconsistent the test asserts the
correct value and says why.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax import _paper as paper

E1_PAPER = np.array(paper.E1)
E2_PAPER = np.array(paper.E2)
E3_PAPER = np.array(paper.E3)
E1_EIG_PAPER = np.array(paper.E1_EIGENVALUES)
E2_EIG_PAPER = np.array(paper.E2_EIGENVALUES)
CONTROLLED = dict(**paper.SEC34, k=18.0, beta=10.0)


def residual_vs_rounding(params, E, decimals, t=0.0):
    """(|f(E)|, the largest |f| that rounding E to `decimals` could explain)."""
    J = np.asarray(hj.jacobian(hj.vector_field, E, params, t))
    res = np.abs(np.asarray(hj.vector_field(t, jnp.asarray(E), params)))
    h = np.broadcast_to(0.5 * 10.0 ** -np.asarray(decimals, float), (J.shape[1],))
    return res, np.abs(J) @ h


def eig(params, E, t=0.0):
    return np.linalg.eigvals(np.asarray(hj.jacobian(hj.vector_field, E, params, t)))


def match_sorted(a, b, atol):
    """Equal as multisets, real and imaginary parts each within atol."""
    key = lambda z: (round(z.real, 2), z.imag)
    a, b = np.array(sorted(a, key=key)), np.array(sorted(b, key=key))
    np.testing.assert_allclose(a.real, b.real, atol=atol)
    np.testing.assert_allclose(a.imag, b.imag, atol=atol)


@pytest.fixture(scope="module")
def table1_eq():
    return hj.find_equilibria(hj.HeliParams())


@pytest.fixture(scope="module")
def controlled_eq():
    return hj.find_equilibria(hj.HeliParams(**CONTROLLED))


def test_every_equilibrium_satisfies_the_identities(table1_eq, controlled_eq):
    for eqs, p, t, trace in ((table1_eq, hj.HeliParams(), 0.0, -20.0), (controlled_eq, hj.HeliParams(**CONTROLLED), np.inf, None)):
        assert len(eqs) >= 2
        for E, ev in zip(np.asarray(eqs.states), np.asarray(eqs.eigenvalues)):
            assert np.max(np.abs(np.asarray(hj.vector_field(t, jnp.asarray(E), p)))) < 1e-10
            tr = np.trace(np.asarray(hj.jacobian(hj.vector_field, E, p, t)))
            assert ev.sum().real == pytest.approx(tr, rel=1e-10)
            assert abs(ev.sum().imag) < 1e-9
            if trace is not None:
                assert tr == pytest.approx(trace, rel=1e-12)  # Eq. 14


def test_E1(table1_eq):
    p = hj.HeliParams()
    i = table1_eq.nearest(E1_PAPER)
    E1 = np.asarray(table1_eq.states[i])
    assert table1_eq.labels[i] == "stable-focus"  # "a sink or a stable focus"
    # The printed E1 is not self-consistent: its omega_y residual exceeds what
    # 4-decimal rounding allows. The paper read E1 off a finite-time simulation
    # ("approach approximate steady states"); the true E1 differs by up to
    # 6e-4 (omega_z = -29.5457, printed -29.5451). It agrees to 3 decimals.
    res, bound = residual_vs_rounding(p, E1_PAPER, 4)
    assert res[1] > bound[1]
    np.testing.assert_allclose(E1, E1_PAPER, atol=1e-3)
    assert np.max(np.abs(E1 - E1_PAPER)) > 5e-5  # ... and not to 4
    # The printed eigenvalues are self-consistent (sum = -20 = -2/tau) and are
    # exactly those of J at the printed (rounded) E1, to every printed digit:
    assert E1_EIG_PAPER.sum().real == pytest.approx(-20.0, abs=2e-4)
    match_sorted(eig(p, E1_PAPER), E1_EIG_PAPER, atol=0.5e-4 + 1e-12)
    # At the true E1 they move by up to 2e-3 (the real eigenvalue -2.5947).
    match_sorted(np.asarray(table1_eq.eigenvalues[i]), E1_EIG_PAPER, atol=2.5e-3)


def test_E2(table1_eq):
    p = hj.HeliParams()
    i = table1_eq.nearest(E2_PAPER)
    E2 = np.asarray(table1_eq.states[i])
    assert table1_eq.labels[i] == "saddle-focus"
    # omega_x, omega_z and a agree to every printed digit.
    for j, d in ((0, 5), (2, 5), (3, 4)):
        assert abs(E2[j] - E2_PAPER[j]) <= 0.5 * 10.0**-d, j
    # omega_y and b are off by 2 and 1 units of the last printed digit
    # (-0.73979, 6.37713): the printed point's omega_x residual exceeds the
    # rounding bound, so those last digits are not self-consistent.
    res, bound = residual_vs_rounding(p, E2_PAPER, [5, 5, 5, 4, 5])
    assert res[0] > bound[0]
    assert np.all(np.abs(E2 - E2_PAPER) <= 2.5 * 10.0 ** -np.array([5, 5, 5, 4, 5]))
    # The printed lambda_3 = +12.0954 is a sign typo: the printed spectrum then
    # sums to +4.19, but the trace is -2/tau = -20. With -12.0954 it sums to -20.
    assert E2_EIG_PAPER.sum().real == pytest.approx(4.19, abs=0.01)
    fixed = E2_EIG_PAPER.copy()
    fixed[2] = -12.0954
    assert fixed.sum().real == pytest.approx(-20.0, abs=2e-4)
    match_sorted(eig(p, E2_PAPER), fixed, atol=0.5e-4 + 1e-12)
    match_sorted(np.asarray(table1_eq.eigenvalues[i]), fixed, atol=2e-4)


def test_E3_controlled(controlled_eq):
    p = hj.HeliParams(**CONTROLLED)
    # The printed E3 is not an equilibrium of Eq. 16: da/dt = 45.8 there.
    res, bound = residual_vs_rounding(p, E3_PAPER, 4, t=np.inf)
    assert res[3] > 40.0 > bound[3]
    # The sign of a is a typo: with a = +0.0308 the residual drops 2600-fold,
    # and the k = 18 orbit of Fig. 7d indeed settles at a = +0.0308
    # (test_lyapunov::test_controlled_orbits_of_sect5).
    fixed = E3_PAPER.copy()
    fixed[3] = +0.0308
    i = controlled_eq.nearest(fixed)
    E3 = np.asarray(controlled_eq.states[i])
    assert controlled_eq.labels[i] == "stable-focus"
    # omega_x, a (sign fixed) and b agree to every printed digit.
    for j in (0, 3, 4):
        assert abs(E3[j] - fixed[j]) <= 0.5e-4, j
    # omega_y and omega_z do not (-0.0518 vs -0.0513, -0.3016 vs -0.3039), and
    # the printed pair is inconsistent: their residuals exceed the rounding bound.
    res, bound = residual_vs_rounding(p, fixed, 4, t=np.inf)
    assert res[1] > bound[1] and res[2] > bound[2]
    np.testing.assert_allclose(E3[1:3], [-0.0518, -0.3016], atol=0.5e-4)
    # Sink: every eigenvalue has a negative real part; the control adds
    # -A_lon k beta sech^2(beta a) ~ -688 to the trace.
    ev = np.asarray(controlled_eq.eigenvalues[i])
    assert np.all(ev.real < 0)
    sech2 = 1 / np.cosh(10 * E3[3]) ** 2
    assert ev.sum().real == pytest.approx(-20.0 - 4.2 * 18 * 10 * sech2, rel=1e-10)


def test_search_is_generic_and_deterministic():
    p = hj.HeliParams()
    a = hj.find_equilibria(p, n_starts=512, seed=1)
    b = hj.find_equilibria(p, n_starts=512, seed=1)
    np.testing.assert_array_equal(a.states, b.states)
    # Another design still finds E1 and E2.
    c = hj.find_equilibria(p, n_starts=1024, seed=7)
    for E in (E1_PAPER, E2_PAPER):
        assert np.linalg.norm(np.asarray(c.states[c.nearest(E)]) - E) < 1e-3
    assert all(x >= 1 for x in np.asarray(a.hits))


def test_labels():
    assert hj.classify_eigenvalues(np.array([-1.0, -2.0])) == "stable-node"
    assert hj.classify_eigenvalues(np.array([-1 + 2j, -1 - 2j, -3])) == "stable-focus"
    assert hj.classify_eigenvalues(np.array([1.0, 2.0])) == "unstable-node"
    assert hj.classify_eigenvalues(np.array([1 + 1j, 1 - 1j])) == "unstable-focus"
    assert hj.classify_eigenvalues(np.array([1.0, -2.0])) == "saddle"
    assert hj.classify_eigenvalues(np.array([1 + 1j, 1 - 1j, -3])) == "saddle-focus"
    assert hj.classify_eigenvalues(np.array([0.0, -1.0])) == "non-hyperbolic"


def test_bad_search_box():
    with pytest.raises(ValueError, match="upper"):
        hj.find_equilibria(hj.HeliParams(), lower=(0,) * 5, upper=(0,) * 5)
    with pytest.raises(ValueError, match="n_starts"):
        hj.find_equilibria(hj.HeliParams(), n_starts=0)


def test_exact_exponents_only_at_an_equilibrium():
    from helijax._equilibria import exact_exponents

    A = jnp.array([[-1.0, 2.0], [-2.0, -1.0]])
    lin = lambda t, y, a: a @ y
    np.testing.assert_allclose(exact_exponents(lin, jnp.zeros(2), A), [-1.0, -1.0], atol=1e-12)
    assert exact_exponents(lin, jnp.ones(2), A) is None
