"""Regime evidence (helijax._analysis.evidence) on systems whose answer is known analytically.

All six test systems run as lanes of ONE batch through one vector field (a
``lax.switch`` on the lane's case index), so the Lyapunov kernel and the
evidence window compile once: the whole module takes seconds, not minutes.
Each lane pads its state to 6 components; the padding decays at rate 1,
below every exponent that matters here, so L1 and L2 are the system's own.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._analysis.evidence import (EvidenceError, EvidenceFlag, EvidenceSpec, base_structure, frequencies,
                               observable_index, regime_with_evidence)
from helijax._analysis.regimes import Regime, refine_regime

GOLD = (1 + math.sqrt(5)) / 2
MU = 0.002


def _torus(y):
    # A damped oscillator x'' + 0.5 x' + 4 x = c1 + c2 forced by two attracting
    # unit cycles at 1 and GOLD rad/s: exponents 0, 0 (the two phases), the
    # rest negative; x carries both frequencies: a 2-torus.
    x, v, c1, s1, c2, s2 = y
    r1, r2 = c1 * c1 + s1 * s1, c2 * c2 + s2 * s2
    return jnp.stack([v, -0.5 * v - 4 * x + c1 + c2, c1 - s1 - r1 * c1, s1 + c1 - r1 * s1,
                      c2 - GOLD * s2 - r2 * c2, s2 + GOLD * c2 - r2 * s2])


def _hopf_mu(mu):
    # Supercritical Hopf normal form z' = (mu + i) z - |z|^2 z: a cycle of radius
    # sqrt(mu) attracting at rate 2 mu (0.004 /s at mu = 0.002), inside the zero band (3/500 s).
    def f(y):
        x, v = y[0], y[1]
        r = x * x + v * v
        return jnp.concatenate([jnp.stack([mu * x - v - r * x, mu * v + x - r * v]), -y[2:]])
    return f


_hopf, _hopf_slow = _hopf_mu(MU), _hopf_mu(MU / 2)


def _damped(y):
    # x'' + 0.01 x' + x = 0: a sink whose exponents, -0.005 (twice), lie inside the zero band.
    return jnp.concatenate([jnp.stack([y[1], -0.01 * y[1] - y[0]]), -y[2:]])


def _lorenz(y):
    x, u, z = y[0], y[1], y[2]
    return jnp.concatenate([jnp.stack([10 * (u - x), x * (28 - z) - u, x * u - 8 / 3 * z]), -y[3:]])


def _rossler(y):
    x, u, z = y[0], y[1], y[2]
    return jnp.concatenate([jnp.stack([-u - z, x + 0.2 * u, 0.2 + z * (x - 5.7)]), -y[3:]])


CASES = {  # name: (field, y0, expected regime)
    "torus": (_torus, [1.0, 0, 1, 0, 1, 0], Regime.QUASI_PERIODIC),
    "hopf_far": (_hopf, [0.1, 0, 0, 0, 0, 0], Regime.PERIODIC),
    # mu = 0.001 from r = 0.1: 13 % above the cycle after 700 s, 4 % after one
    # window, 0.5 % after three: it is run on until it settles.
    "hopf_slow": (_hopf_slow, [0.1, 0, 0, 0, 0, 0], Regime.PERIODIC),
    "damped": (_damped, [1.0, 0, 0, 0, 0, 0], Regime.SINK),
    "lorenz": (_lorenz, [1.0, 1, 1, 0, 0, 0], Regime.CHAOTIC),
    "rossler": (_rossler, [1.0, 1, 1, 0, 0, 0], Regime.CHAOTIC),
}
NAMES = list(CASES)
FIELDS = [c[0] for c in CASES.values()]


def field(t, y, case):
    return jax.lax.switch(case, FIELDS, y)


def field_arith(t, y, case):
    # The same six systems without a switch (a float case index, no integer
    # leaf), so the native evidence window can compile them: exactly the
    # active field, since 1 * a + 0 * b == a in IEEE arithmetic for finite b.
    return sum(jnp.where(case == i, 1.0, 0.0) * g(y) for i, g in enumerate(FIELDS))


@pytest.fixture(scope="module")
def runs():
    y0 = np.array([c[1] for c in CASES.values()], float)
    cases = np.arange(len(CASES), dtype=np.int32)
    r = hj.lyapunov_batch(field, y0, cases, in_axes=0, k=2, backend="xla")
    out = regime_with_evidence(field, r, cases, in_axes=0)
    return r, out


# Tier 2: the six systems' run with default settings (a 40 s XLA compile of the switched field, module fixture); tier 1 covers the evidence in test_sweep_writes_the_evidence_outputs, test_base_structure_on_exact_spectra and the native window test.
@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_known_systems_get_their_regime_with_default_settings(runs, name):
    _, out = runs
    i = NAMES.index(name)
    got = Regime(int(out["regime"][i]))
    assert got == CASES[name][2], (name, got.name, EvidenceFlag.describe(out["regime_evidence"][i]),
                                   out["frequency"][i], out["k01"][i])


@pytest.fixture(scope="module")
def runs_native(runs):
    r, _ = runs
    cases = np.arange(len(CASES), dtype=float)
    return regime_with_evidence(field_arith, r, cases, in_axes=0, backend="native")


# Tier 2: the six systems' run with default settings (a 40 s XLA compile of the switched field, module fixture); tier 1 covers the evidence in test_sweep_writes_the_evidence_outputs, test_base_structure_on_exact_spectra and the native window test.
@pytest.mark.slow
def test_the_native_window_gives_every_system_its_regime(runs, runs_native):
    """The window integrated by the native kernel: the same labels and frequencies as the XLA window."""
    _, out = runs
    for i, name in enumerate(NAMES):
        assert Regime(int(runs_native["regime"][i])) == CASES[name][2], (name, EvidenceFlag.describe(
            runs_native["regime_evidence"][i]))
    regular = [NAMES.index(n) for n in ("torus", "hopf_far", "hopf_slow", "damped")]
    np.testing.assert_allclose(runs_native["frequency"][regular], out["frequency"][regular], rtol=1e-9)
    np.testing.assert_array_equal(runs_native["regime_evidence"][regular], out["regime_evidence"][regular])


def test_native_window_series_equals_the_xla_one_to_rounding():
    """A short window of two Fig. 6c points and a lane that blows up (y' = a y^2 from 1 at a = 1: t = 1)."""
    from helijax._native import window as native_window
    from helijax._analysis.evidence import window_series
    from helijax._model import batch_axes

    spec = EvidenceSpec(n_samples=256)
    p = hj.HeliParams(I_x=0.29, I_y=np.array([0.0896, 0.2]), I_z=np.array([0.2289, 0.26]))
    y0 = np.array([[0.3, -0.2, 0.1, 0.05, 0.0], [0.01, 0.02, -0.01, 0.0, 0.0]])
    t0 = np.array([1000.0, 3.0])
    got = [window_series(hj.vector_field, y0, p, t0, 2e-3, 7, spec, in_axes=batch_axes(p), backend=b)
           for b in ("native", "xla")]
    (xn, yn, sn), (xx, yx, sx) = got
    assert np.all(np.isfinite(xn)) and np.all(sn == 0) and np.all(sx == 0)
    np.testing.assert_allclose(xn, xx, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(yn, yx, rtol=1e-11, atol=1e-13)

    def blow(t, y, a):
        return a * y * y

    a = np.array([1.0, -1.0])
    x1, y1, s1 = native_window.record(blow, np.ones((2, 1)), a, 0, np.zeros(2), 0.01, 5, 64, 0)
    x2, y2, s2 = window_series(blow, np.ones((2, 1)), a, np.zeros(2), 0.01, 5, EvidenceSpec(n_samples=256),
                               in_axes=0, backend="xla")
    x2 = x2[:, :64]
    assert s1[0] != 0 and s1[1] == 0
    np.testing.assert_array_equal(np.isnan(x1), np.isnan(x2))
    bad = np.flatnonzero(np.isnan(x1[0]))
    assert 15 <= bad[0] <= 25 and np.all(np.isnan(x1[0, bad[0]:]))  # the blow-up is near t = 1 (sample 20)
    np.testing.assert_allclose(x1[1], 1 / (1 + 0.05 * np.arange(1, 65)), rtol=1e-8)  # y = 1/(1 + t)
    np.testing.assert_allclose(y1[0], x1[0, bad[0] - 1], rtol=1e-12)  # frozen at its last good sample


# Tier 2: the six systems' run with default settings (a 40 s XLA compile of the switched field, module fixture); tier 1 covers the evidence in test_sweep_writes_the_evidence_outputs, test_base_structure_on_exact_spectra and the native window test.
@pytest.mark.slow
def test_the_exponents_alone_cannot_tell_these_apart(runs):
    """The reason for the evidence: by the zero band, the slow cycle and the weak sink look like tori."""
    _, out = runs
    before = {n: Regime(int(out["regime_exponents"][i])) for i, n in enumerate(NAMES)}
    assert before["hopf_far"] == Regime.QUASI_PERIODIC
    assert before["damped"] == Regime.QUASI_PERIODIC


# Tier 2: the six systems' run with default settings (a 40 s XLA compile of the switched field, module fixture); tier 1 covers the evidence in test_sweep_writes_the_evidence_outputs, test_base_structure_on_exact_spectra and the native window test.
@pytest.mark.slow
def test_frequencies_are_the_analytic_ones(runs):
    _, out = runs
    f = out["frequency"]
    # The torus: 1/(2 pi) and GOLD/(2 pi) Hz, to far better than 1/T (T ~ 500 s: 2e-3 Hz).
    tor = np.sort(f[NAMES.index("torus")][np.isfinite(f[NAMES.index("torus")])])
    np.testing.assert_allclose(tor, [1 / (2 * np.pi), GOLD / (2 * np.pi)], atol=2e-5)
    # The Hopf cycle turns at exactly 1 rad/s (theta' = 1 in the normal form).
    np.testing.assert_allclose(out["base_frequency"][NAMES.index("hopf_far"), 0], 1 / (2 * np.pi), atol=2e-5)
    # The damped oscillator: sqrt(1 - 0.005^2) / (2 pi).
    np.testing.assert_allclose(out["base_frequency"][NAMES.index("damped"), 0],
                               math.sqrt(1 - 0.005**2) / (2 * np.pi), atol=2e-5)


# Tier 2: the six systems' run with default settings (a 40 s XLA compile of the switched field, module fixture); tier 1 covers the evidence in test_sweep_writes_the_evidence_outputs, test_base_structure_on_exact_spectra and the native window test.
@pytest.mark.slow
def test_a_cycle_reached_late_is_run_on_and_the_budget_matters(runs):
    """At mu = 0.001 the cycle is still 4 % away after the first window: the window is repeated."""
    r, out = runs
    i, j = NAMES.index("hopf_slow"), NAMES.index("torus")
    assert out["t_measure_used"][i] > out["t_measure_used"][j] + 400  # at least one more window
    assert out["t_measure_used"][i] <= 500 + 4 * 500 + 1  # within the budget of 4 windows
    assert not out["converging"][i]
    cases = np.array([i], np.int32)
    one = jax.tree_util.tree_map(lambda x: x[i:i + 1], r)
    short = regime_with_evidence(field, one, cases, in_axes=0, spec=EvidenceSpec(budget=1))
    assert short["converging"][0] and Regime(int(short["regime"][0])) == Regime.UNDETERMINED
    assert short["regime_evidence"][0] & EvidenceFlag.CONVERGING


# Tier 2: the module fixture's 40 s compile, as above.
@pytest.mark.slow
def test_a_chaotic_lane_is_not_run_on_after_a_broadband_window(runs):
    """The chaotic lanes (L1 above the band) whose window is broadband stop after that one window and are not
    flagged converging: the trend of a broadband orbit's strongest peak is no convergence. Lorenz's window is
    broadband; the slowly attracting cycle is still run on (above)."""
    r, out = runs
    es, b = EvidenceSpec(), r.benettin
    window = es.sample_steps(b.t_measure, b.dt) * es.n_samples * b.dt  # one window: about the run's t_measure
    chaotic = [i for i in range(len(NAMES)) if out["regime_exponents"][i] == Regime.CHAOTIC]
    assert NAMES.index("lorenz") in chaotic
    assert out["regime_evidence"][NAMES.index("lorenz")] & EvidenceFlag.BROADBAND
    for i in chaotic:
        if out["regime_evidence"][i] & EvidenceFlag.BROADBAND:
            assert out["t_measure_used"][i] == pytest.approx(b.t_measure + window, abs=1e-6), NAMES[i]
            assert not out["converging"][i] and not out["regime_evidence"][i] & EvidenceFlag.CONVERGING
            assert Regime(int(out["regime"][i])) == Regime.CHAOTIC


def test_refine_rules_on_flag_combinations():
    E, R = EvidenceFlag, Regime
    ex = int(E.EXAMINED)
    reg = [R.QUASI_PERIODIC, R.PERIODIC, R.QUASI_PERIODIC, R.CHAOTIC, R.CHAOTIC, R.SINK, R.PERIODIC, R.QUASI_PERIODIC]
    ev = [ex | E.ONE_BASE, ex | E.TWO_BASE, ex | E.BROADBAND, ex | E.ONE_BASE, ex | E.BROADBAND, 0,
          ex | E.ONE_BASE | E.DECAYING, ex | E.BROADBAND | E.DECAYING]
    out, flags = refine_regime(np.array(reg), np.array([int(e) for e in ev]))
    assert [R(int(c)) for c in out] == [R.PERIODIC, R.UNDETERMINED, R.UNDETERMINED, R.UNDETERMINED, R.CHAOTIC,
                                        R.SINK, R.SINK, R.UNDETERMINED]
    assert [bool(f & E.CONFLICT) for f in flags] == [False, True, True, True, False, False, False, True]


def test_a_chaotic_01_test_against_a_regular_spectrum_in_the_band_is_a_conflict():
    """The converse of the chaotic rule: K > 0.5 against a one- or two-base spectrum leaves the label open;
    without a 0-1 test (too few periods) the spectrum decides alone, in both directions."""
    E, R = EvidenceFlag, Regime
    ex = int(E.EXAMINED)
    cases = [  # (exponents, evidence, expected, conflict)
        (R.QUASI_PERIODIC, ex | E.ONE_BASE | E.DECAYING | E.CHAOS_01, R.UNDETERMINED, True),
        (R.QUASI_PERIODIC, ex | E.ONE_BASE | E.DECAYING | E.NO_01, R.SINK, False),
        (R.QUASI_PERIODIC, ex | E.TWO_BASE | E.CHAOS_01, R.UNDETERMINED, True),
        (R.QUASI_PERIODIC, ex | E.TWO_BASE, R.QUASI_PERIODIC, False),
        (R.PERIODIC, ex | E.ONE_BASE | E.NO_01, R.PERIODIC, False),
        (R.CHAOTIC, ex | E.ONE_BASE | E.NO_01, R.CHAOTIC, False),
        (R.CHAOTIC, ex | E.ONE_BASE, R.UNDETERMINED, True),
    ]
    out, flags = refine_regime(np.array([c[0] for c in cases]), np.array([int(c[1]) for c in cases]))
    assert [R(int(o)) for o in out] == [c[2] for c in cases]
    assert [bool(f & E.CONFLICT) for f in flags] == [c[3] for c in cases]


def test_no_01_test_on_a_window_with_few_periods():
    """A line at 0.0118 Hz over 508 s (6 periods, Fig. 6c's sampling): decimated to 4 samples a period the
    test would regress over 3 lags (it gave K = 0.97 for a decaying line); K is not computed there."""
    from helijax._analysis.evidence import MIN_PERIODS_01, _k01

    dt_s, m = 0.062, 8192
    t = np.arange(m) * dt_s
    slow = np.exp(-0.002 * t) * np.cos(2 * np.pi * 0.0118 * t)
    fast = np.cos(2 * np.pi * 0.5 * t) + 0.3 * np.cos(2 * np.pi * 0.5 * GOLD * t)
    assert 0.0118 * m * dt_s < MIN_PERIODS_01 < 0.5 * m * dt_s
    k = jax.jit(jax.vmap(lambda x, f1: _k01(x, f1, dt_s, EvidenceSpec())))
    k_slow, k_fast = np.asarray(k(jnp.asarray(np.stack([slow, fast])), jnp.asarray([0.0118, 0.5])))
    assert math.isnan(k_slow)
    assert k_fast < 0.5  # a torus: regular


def test_base_structure_on_exact_spectra():
    tol = 0.5 / 500
    sig = np.array([True, True, True, True, False])
    f0 = 0.3
    one, two, bases = base_structure(jnp.array([f0, 2 * f0, 3 * f0, 5 * f0, np.nan]), jnp.array(sig), tol)
    assert bool(one) and not bool(two)
    np.testing.assert_allclose(bases[0], f0)
    fa, fb = 0.3, 0.3 * GOLD
    one, two, bases = base_structure(jnp.array([fa, fb, fa + fb, fb - fa, np.nan]), jnp.array(sig), tol)
    assert not bool(one) and bool(two)


def test_frequency_refinement_beats_the_resolution():
    dt_s, m = 0.06, 8192
    t = np.arange(m) * dt_s
    f1, f2 = 0.2371, 0.2371 * math.sqrt(2)
    x = np.cos(2 * np.pi * f1 * t + 0.3) + 0.2 * np.sin(2 * np.pi * f2 * t)
    fr, amp, sig = frequencies(jnp.asarray(x), dt_s, 4, 1e-3)
    assert int(np.sum(sig)) == 2
    np.testing.assert_allclose(np.asarray(fr[:2]), [f1, f2], atol=1e-3 / (m * dt_s))
    np.testing.assert_allclose(np.asarray(amp[:2]), [1.0, 0.2], rtol=1e-3)


@pytest.mark.parametrize("kw, culprit", [({"observable": -1}, "observable"), ({"budget": 0.5}, "budget"),
                                          ({"n_samples": 10}, "n_samples")])
def test_bad_settings_get_a_one_line_error(kw, culprit):
    with pytest.raises(EvidenceError, match=culprit) as exc:
        EvidenceSpec(**kw)
    assert "\n" not in str(exc.value)


def test_unknown_observable_is_refused_before_any_run():
    with pytest.raises(EvidenceError, match="unknown observable 'omega_q'.*omega_x"):
        observable_index("omega_q", hj.STATE_NAMES)
    with pytest.raises(EvidenceError, match="unknown observable 7"):
        EvidenceSpec(observable=7).check_state(5)


def test_sweep_writes_the_evidence_outputs(tmp_path):
    from helijax._sweep import EVIDENCE_OUTPUTS, OUTPUTS

    spec = hj.SweepSpec("ev", (hj.Axis.of("I_y", [0.0896, 0.1244]),), params={"I_x": 0.29, "I_z": 0.2289},
                        k=3, dt=2e-3, t_transient=100.0, t_measure=100.0, outputs=OUTPUTS + EVIDENCE_OUTPUTS,
                        evidence_budget=2)
    hj.run_sweep(spec, str(tmp_path / "ev.h5"), progress=False)
    d = hj.load(str(tmp_path / "ev.h5"))
    assert d["frequency"].dims == ("I_y", "peak") and d["frequency"].attrs["units"] == "Hz"
    assert d["regime_evidence"].attrs["flag_meanings"].split()[:3] == ["examined", "one_base", "two_base"]
    examined = (d["regime_evidence"].values & EvidenceFlag.EXAMINED) != 0
    assert examined.any(), d["regime"].values
    used = d["t_measure_used"].values
    # An examined point measured its Lyapunov time plus 1..budget windows of ~t_measure each.
    assert np.all(used[examined] > 190) and np.all(used[examined] < 100 + 2 * 110)
    assert np.all(np.isfinite(d["frequency"].values[examined, 0]))
    assert set(np.unique(d["converging"].values)) <= {0, 1}


def test_sweep_refuses_bad_evidence_settings():
    from helijax._sweep import EVIDENCE_OUTPUTS, OUTPUTS

    ax = (hj.Axis.of("I_y", [0.1]),)
    with pytest.raises(hj.SweepError, match="unknown observable 'omega_w'"):
        hj.SweepSpec("ev", ax, outputs=OUTPUTS + EVIDENCE_OUTPUTS, evidence_observable="omega_w")
    with pytest.raises(hj.SweepError, match="budget"):
        hj.SweepSpec("ev", ax, outputs=OUTPUTS + ("frequency",), evidence_budget=0)


def test_point_cli_prints_the_evidence_and_refuses_bad_input(capsys):
    from helijax.cli import main

    assert main(["point", "--lyapunov", "--observable", "omega_w"]) == 2
    assert "unknown observable 'omega_w'" in capsys.readouterr().err
    assert main(["point", "--lyapunov", "--budget", "0"]) == 2
    assert "budget must be a number >= 1" in capsys.readouterr().err


def test_report_rows_come_from_the_runs_map_and_follow_their_rule(tmp_path):
    """The Fig. 6c evidence rows are counted from the run's own map (no stored result); the Wilson rule decides."""
    from helijax._report import Row
    from helijax._report.evidence import CATEGORIES, quasi_periodic_rows, summarise_map

    def verdict(torus, n):
        base = dict.fromkeys(("points", *CATEGORIES, "aliased"), 0)
        return quasi_periodic_rows({**base, "points": n, "torus": torus, "periodic": n - torus}, Row, "s")[0].verdict

    # 60/100: Wilson [0.50, 0.69] just above 1/2; 40/100 below; 50/100 straddles.
    assert (verdict(61, 100), verdict(39, 100), verdict(50, 100)) == ("agrees", "differs", "unresolved")
    # The slow-cycle points: quasi-periodic by their exponents, examined by the evidence, each counted once.
    spec = hj.SweepSpec("ev", axes=(hj.Axis.of("I_y", [0.1, 0.15]), hj.Axis.of("I_z", [0.2, 0.25])),
                        params={"I_x": 0.29}, k=3, dt=2e-3, t_transient=500.0, t_measure=500.0)
    out = str(tmp_path / "ev.h5")
    hj.run_sweep(spec, out, progress=False)
    ds = hj.load(out)
    s = summarise_map(ds)
    assert s["points"] >= 1 and s["points"] == sum(s[c] for c in CATEGORIES)
    assert s["torus"] == int((ds.regime.values == hj.Regime.QUASI_PERIODIC).sum())
