"""Curves of cycle bifurcations in two parameters (continue_cycle_curve) and closed cycle branches.

Exact cases, built so that the cycle, its multipliers and the bifurcation curve are known in closed form
(the base cycle is the unit circle rho = 1 turning at w1 = 1 + 0.2 b, period 2 pi / w1; transverse
coordinates u = rho - 1 and z or v):

* ``torus``: Hopf normal-form dynamics (nu +- i w2) across the cycle, nu = a - b^2, w2 = 0.3 + 0.1 b:
  multipliers exp((nu +- i w2) T); a Neimark-Sacker curve a = b^2 with angle 2 pi w2 / w1;
* ``mobius``: the transverse plane turns by half a revolution per period (a Möbius band), with rates
  (nu, -1) in the turning frame: multipliers -exp(nu T), -exp(-T); a period-doubling curve a = b^2
  (nu = a - b^2); with nu = sigma - a^2 the doubled cycle exists for |a| < sqrt(sigma): a closed
  branch (a period-doubling bubble) between the two period doublings;
* ``isola``: r' = r g, g = sigma - (r - 1)^2 - lam^2: the cycles r = 1 +- sqrt(sigma - lam^2) form a
  closed branch in lam with folds of cycles at lam = +-sqrt(sigma): a fold curve lam^2 = sigma.

Published curves (slow): the MatCont ``tor`` demo's Neimark-Sacker and period-doubling points continued
in (nu, gamma), checked against continue_cycle run independently at other gamma; Rössler's first period
doubling continued in (c, b), checked the same way.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._bifurcation.continuation import load_curves, save_curves
from helijax._bifurcation.cycle_branches import CycleEvent, continue_cycle
from helijax._bifurcation.cycle_curves import continue_cycle_curve, cycle_curve_points
from helijax._bifurcation.shooting import CycleError, find_cycle

S = hj.Shooting(steps=200)


def _w1(p):
    return 1.0 + 0.2 * p["b"]


def torus(t, y, p):
    w1, w2, nu = _w1(p), 0.3 + 0.1 * p["b"], p["a"] - p["b"] ** 2
    rho = jnp.sqrt(y[0] ** 2 + y[1] ** 2)
    u, v = rho - 1.0, y[2]
    s = u * u + v * v
    du = nu * u - w2 * v - s * u
    dv = w2 * u + nu * v - s * v
    return jnp.stack([du * y[0] / rho - w1 * y[1], du * y[1] / rho + w1 * y[0], dv])


def mobius(t, y, p):
    w1 = _w1(p)
    nu = p["a"] - p["b"] ** 2 if "sig" not in p else p["sig"] - p["a"] ** 2
    rho = jnp.sqrt(y[0] ** 2 + y[1] ** 2)
    c, s_ = y[0] / rho, y[1] / rho  # cos and sin of the angle phi; the frame turns by phi / 2
    u, z = rho - 1.0, y[2]
    s = u * u + z * z
    k = 0.5 * (nu - 1.0) - s
    # R(phi/2)^T diag(nu - s, -1 - s) R(phi/2) + (w1 / 2) J, written with cos(phi), sin(phi) only.
    du = k * u + 0.5 * (nu + 1.0) * (c * u + s_ * z) - 0.5 * w1 * z
    dz = k * z + 0.5 * (nu + 1.0) * (s_ * u - c * z) + 0.5 * w1 * u
    return jnp.stack([du * c - w1 * y[1], du * s_ + w1 * y[0], dz])


def isola(t, y, p):
    r = jnp.sqrt(y[0] ** 2 + y[1] ** 2)
    g = p["sig"] - (r - 1.0) ** 2 - p["lam"] ** 2
    return jnp.stack([y[0] * g - 2.0 * y[1], y[1] * g + 2.0 * y[0]])


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


# ---------------------------------------------------------------------------
# Exact curves (fast: each starts from the exact event, one compile)
# ---------------------------------------------------------------------------

def event(kind, parameter, state, period, angle):
    return CycleEvent(kind, parameter, np.asarray(state, float), period, np.zeros(len(state), complex), angle,
                      (parameter, parameter), (0.0, 0.0), 0, True)


# Tier 2: 11 s of compiles; the PD and fold curve tests cover continue_cycle_curve in tier 1.
@pytest.mark.slow
def test_neimark_sacker_curve_is_exact():
    """From the NS point (a, b) = (0, 0): the curve a = b^2, angle 2 pi w2 / w1, |mu| = 1, T = 2 pi / w1."""
    ev = event("neimark_sacker", 0.0, [1.0, 0.0, 0.0], 2 * np.pi, 0.6 * np.pi)
    cc = continue_cycle_curve(torus, ev, {"a": 0.0, "b": 0.0}, ("b", "a"), (0.0, 0.8), spec=S, dp_max=0.05)
    P = np.asarray(cc.points)
    assert cc.kind == "neimark_sacker" and cc.end == "box" and len(cc) > 10 and P[-1, 0] > 0.8
    w1 = 1.0 + 0.2 * P[:, 0]
    # RK4 with 200 steps per period: the discrete flow's NS curve lies O(h^4) ~ 1e-8 from the exact one.
    assert np.max(np.abs(P[:, 1] - P[:, 0] ** 2)) < 1e-6
    assert np.max(np.abs(cc.angles - 2 * np.pi * (0.3 + 0.1 * P[:, 0]) / w1)) < 1e-6
    assert np.max(np.abs(cc.periods - 2 * np.pi / w1)) < 1e-6
    assert np.max(cc.condition) < 1e-9  # the recomputed multipliers: a pair on the unit circle
    assert np.max(cc.residual) < 1e-9
    (a_at,) = cycle_curve_points(cc, 0.5, axis=0)
    assert abs(a_at - 0.25) < 1e-3  # a chord's interpolation error


def test_period_doubling_curve_is_exact(tmp_path):
    """From the PD point (a, b) = (0, 0): the curve a = b^2 with a multiplier at -1; HDF5 round trip."""
    ev = event("period_doubling", 0.0, [1.0, 0.0, 0.0], 2 * np.pi, np.pi)
    cc = continue_cycle_curve(mobius, ev, {"a": 0.0, "b": 0.0}, ("b", "a"), (0.0, -0.6), spec=S, dp_max=0.05)
    P = np.asarray(cc.points)
    assert cc.kind == "period_doubling" and cc.end == "box" and len(cc) > 8 and P[-1, 0] < -0.6
    assert np.max(np.abs(P[:, 1] - P[:, 0] ** 2)) < 1e-6
    assert np.max(cc.condition) < 1e-9 and np.allclose(cc.angles, np.pi)
    assert np.max(np.abs(cc.periods - 2 * np.pi / (1 + 0.2 * P[:, 0]))) < 1e-6
    path = str(tmp_path / "c.h5")
    save_curves(path, [cc], {"system": "mobius"})
    (d,) = load_curves(path)
    assert d["kind"] == "period_doubling" and d["parameters"] == ("b", "a") and d["end"] == "box"
    for name in ("points", "states", "residual", "periods", "angles", "multipliers"):
        assert np.array_equal(d[name], np.asarray(getattr(cc, name))), name


# Tier 2: 7.5 s; tier 1 covers continue_cycle_curve with the period-doubling curve test.
@pytest.mark.slow
def test_fold_of_cycles_curve_is_exact():
    """The isola's fold at (sigma, lam) = (0.25, 0.5), r = 1, continued in sigma: lam^2 = sigma, a multiplier at +1."""
    ev = event("fold", 0.5, [1.0, 0.0], np.pi, 0.0)
    cc = continue_cycle_curve(isola, ev, {"lam": 0.5, "sig": 0.25}, ("sig", "lam"), (0.25, 0.6), spec=S, dp_max=0.02)
    P = np.asarray(cc.points)
    assert cc.kind == "cycle_fold" and cc.end == "box" and len(cc) > 8
    assert np.max(np.abs(P[:, 1] ** 2 - P[:, 0])) < 1e-7
    assert np.max(cc.condition) < 1e-7
    assert np.max(np.abs(np.linalg.norm(cc.states, axis=1) - 1.0)) < 1e-7  # the fold is at r = 1


# Tier 2: 7.5 s; the loop detection's rule is in continue_cycle, which tier 1 runs in tests/test_cycles.py.
@pytest.mark.slow
def test_closed_branch_is_traced_once():
    """The period-doubling bubble: switched at the PD a = -sqrt(sigma), the doubled cycle comes back as the same orbit."""
    sig = 0.04
    p = {"a": -0.2, "b": 0.0, "sig": sig}
    pd = event("period_doubling", -0.2, [1.0, 0.0, 0.0], 2 * np.pi, np.pi)
    bub = continue_cycle(mobius, pd, p, "a", (-0.5, 0.5), spec=S, dp_max=0.01, ds_max=0.01, ds=0.005,
                         max_steps=600)
    assert bub.end == "closed", bub.end
    assert len(bub) < 300  # traced once, not up to max_steps
    a = np.asarray(bub.params)
    assert abs(a.max() - np.sqrt(sig)) < 1e-3 and abs(a.min() + np.sqrt(sig)) < 1e-3
    assert np.allclose(bub.periods, 4 * np.pi, rtol=1e-6)  # the doubled cycle: 2 T
    # The bubble x^2 = sigma - a^2 in the turning frame: u = rho - 1 on the section runs over +-sqrt(sigma - a^2).
    u = np.asarray(bub.states)[:, 0] - 1.0
    assert np.max(np.abs(u ** 2 + a ** 2 - sig)) < 1e-4 and u.min() < -0.19 and u.max() > 0.19
    assert bub.stable.all() and bub.events == ()  # its ends are pitchforks of the doubled system: no crossing


def test_bad_input_gets_a_one_line_error():
    ev = event("neimark_sacker", 0.0, [1.0, 0.0, 0.0], 2 * np.pi, 0.6 * np.pi)
    a = {"a": 0.0, "b": 0.0}
    cases = [
        (dict(parameters=("b", "aa")), "unknown parameter 'aa'"),
        (dict(parameters=("b", "b")), "two different names"),
        (dict(span=(0.3, 0.8)), "span starts at 0.3"),
        (dict(args={"a": 0.1, "b": 0.3}, span=(0.3, 0.8)), "event's parameter"),
        (dict(event=ev.__class__("branch_point", *[getattr(ev, k) for k in ("parameter", "state", "period",
                                 "multipliers", "angle", "bracket", "test_values", "index", "refined")])),
         "only period_doubling"),
        (dict(event=CycleEvent("period_doubling", 0.0, np.zeros(3), -1.0, np.zeros(3, complex), np.pi, (0.0, 0.0),
                               (0.0, 0.0), 0, True)), "period must be positive"),
        (dict(free=2), "free must be 0 or 1"),
        (dict(span=(0.0, 0.0)), "span is empty"),
        (dict(box=((0.5, 1.0), (0.0, 1.0))), "outside the box"),
        (dict(backend="gpu"), "backend must be one of"),
    ]
    for change, text in cases:
        kw = dict(event=ev, args=a, parameters=("b", "a"), span=(0.0, 0.8))
        kw.update(change)
        with pytest.raises(CycleError) as e:
            continue_cycle_curve(torus, kw.pop("event"), kw.pop("args"), kw.pop("parameters"), kw.pop("span"),
                                 spec=S, **kw)
        assert text in one_line(e), (change, one_line(e))
    with pytest.raises(CycleError) as e:
        continue_cycle_curve(torus, "not an event", a, ("b", "a"), (0.0, 0.8))
    assert "CycleEvent" in one_line(e)
    # The cycle finder's own bad input, as issue 22 lists it: a state far from any cycle, a period <= 0,
    # a parameter name that does not exist, an equilibrium given as a cycle.
    q = {"lam": 0.0, "sig": 0.25}
    with pytest.raises(CycleError) as e:
        find_cycle(isola, [0.0, 0.0], q)
    assert "equilibrium" in one_line(e)
    with pytest.raises(CycleError) as e:
        find_cycle(isola, [1.5, 0.0], q, period_guess=0.0)
    assert "period_guess" in one_line(e)
    with pytest.raises(CycleError) as e:  # no cycle: every orbit decays to the origin
        find_cycle(isola, [0.3, 0.0], {"lam": 0.0, "sig": -0.25}, max_return_time=20.0)
    assert "no cycle near y0" in one_line(e)
    with pytest.raises(CycleError) as e:
        continue_cycle(isola, ev, q, "lamda", (0.0, 1.0))
    assert "unknown parameter 'lamda'" in one_line(e)


def test_cycle_curves_share_the_curves_file_and_the_overlay(tmp_path):
    """A cycle curve and an equilibrium curve in one curves file; load_curves + draw_curves draw both, by kind."""
    pytest.importorskip("matplotlib")
    import xarray as xr

    from helijax import plot

    iy = np.linspace(0.1, 0.4, 4)
    pts = np.stack([iy, 0.5 * iy], 1)
    cyc = hj.CycleCurve("neimark_sacker", ("I_y", "I_z"), pts, np.zeros((4, 5)), np.full(4, 0.5), np.full(4, 0.4),
                        np.ones((4, 5), complex), np.zeros(4), "box", 256, 1)
    eq = hj.Curve("fold", ("I_y", "I_z"), jnp.asarray(pts[:, ::-1]), jnp.zeros((4, 5)), jnp.zeros(4), "box")
    path = str(tmp_path / "c.h5")
    save_curves(path, [eq, cyc])
    back = load_curves(path)
    assert [d["kind"] for d in back] == ["fold", "neimark_sacker"]
    assert "periods" not in back[0] and np.array_equal(back[1]["angles"], np.full(4, 0.4))
    ds = xr.Dataset({"regime": (("I_y", "I_z"), np.zeros((4, 4), np.int8),
                                {"flag_values": np.arange(7, dtype=np.int8), "flag_meanings": hj.Regime.flag_meanings()})},
                    coords={"I_y": iy, "I_z": iy})
    fig = plot.regime_map(ds)
    plot.draw_curves(fig.axes[0], back, "I_y", "I_z")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "fold curve" in labels and "neimark_sacker curve" in labels


def test_cli_cycle_options_bad_input(capsys):
    from helijax.cli import main

    rc = main(["continue", "--I_y", "0.1", "--I_z", "0.18", "--parameter", "I_z", "--span", "0.06", "0.18",
               "--cycle-y0", "1", "1", "1", "0", "0", "--cycle-steps", "4"])
    err = capsys.readouterr().err
    assert rc == 2 and "--cycle-steps must be >= 8" in err and err.count("\n") == 1
    rc = main(["continue", "--I_y", "0.1", "--I_z", "0.18", "--parameter", "I_z", "--span", "0.06", "0.18",
               "--cycle-y0", "1", "1", "1", "0", "0", "--curve", "I_yy", "0.01", "0.35", "--curves", "x.h5"])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown parameter 'I_yy'" in err and err.count("\n") == 1


# ---------------------------------------------------------------------------
# Through the one-parameter continuation, and published systems (slow)
# ---------------------------------------------------------------------------

@pytest.mark.slow
def test_curves_from_located_events_pass_through_independent_branches():
    """PD (mobius) and fold (isola) located by continue_cycle, continued in b / sigma; at other b and sigma
    continue_cycle alone locates the same points on the curves."""
    p = {"a": -0.2, "b": 0.0}
    c = find_cycle(mobius, [1.0, 0.0, 0.0], p, period_guess=6.0, spec=S)
    b = continue_cycle(mobius, c, p, "a", (-0.2, 0.1), spec=S, dp_max=0.02)
    (pd,) = [e for e in b.events if e.kind == "period_doubling"]
    cc = continue_cycle_curve(mobius, pd, {"a": pd.parameter, "b": 0.0}, ("b", "a"), (0.0, 0.6), spec=S, dp_max=0.05)
    for bv in (0.25, 0.5):
        q = {"a": -0.2, "b": bv}
        br = continue_cycle(mobius, find_cycle(mobius, [1.0, 0.0, 0.0], q, period_guess=6.0, spec=S), q, "a",
                            (-0.2, 0.4), spec=S, dp_max=0.02)
        (e,) = [x for x in br.events if x.kind == "period_doubling"]
        (a_curve,) = cycle_curve_points(cc, bv)
        assert abs(e.parameter - a_curve) < 2e-3 and abs(e.parameter - bv ** 2) < 1e-6
    q = {"lam": 0.0, "sig": 0.25}
    b = continue_cycle(isola, find_cycle(isola, [1.5, 0.0], q, spec=S), q, "lam", (0.0, 1.0), spec=S, dp_max=0.02)
    (fo,) = [e for e in b.events if e.kind == "fold"]
    cc = continue_cycle_curve(isola, fo, {"lam": fo.parameter, "sig": 0.25}, ("sig", "lam"), (0.25, 0.6), spec=S,
                              dp_max=0.02)
    assert np.max(np.abs(np.asarray(cc.points)[:, 1] ** 2 - np.asarray(cc.points)[:, 0])) < 1e-7


TOR = dict(beta=0.5, gamma=-0.6, r=0.6, a3=0.32858, b3=0.93358, nu=-0.9, eps=0.001)


def tor(t, u, p):
    x, y, z = u[0], u[1], u[2]
    return jnp.stack([(-(p["beta"] + p["nu"]) * x + p["beta"] * y - p["a3"] * x ** 3 + p["b3"] * (y - x) ** 3) / p["r"],
                      p["beta"] * x - (p["beta"] + p["gamma"]) * y - z - p["b3"] * (y - x) ** 3,
                      y + p["eps"]])


def tor_events(gamma):
    """The MatCont tor demo's cycle branch from its Hopf point at this gamma: its located events."""
    pr = {**TOR, "gamma": gamma}
    # The equilibrium at nu = -0.9: y = -eps; x solves the first equation (Newton); z the second.
    y, x = -pr["eps"], 0.0
    for _ in range(50):
        g = -(pr["beta"] + pr["nu"]) * x + pr["beta"] * y - pr["a3"] * x ** 3 + pr["b3"] * (y - x) ** 3
        dg = -(pr["beta"] + pr["nu"]) - 3 * pr["a3"] * x ** 2 - 3 * pr["b3"] * (y - x) ** 2
        x -= g / dg
    z = pr["beta"] * x - (pr["beta"] + pr["gamma"]) * y - pr["b3"] * (y - x) ** 3
    b = hj.continue_equilibrium(tor, [x, y, z], pr, "nu", (-0.9, -0.5))
    (hopf,) = [e for e in b.events if e.kind == "hopf"]
    return continue_cycle(tor, hopf, {**pr, "nu": hopf.parameter}, "nu", (-0.65, -0.55), max_steps=300).events


@pytest.mark.slow
def test_tor_neimark_sacker_and_period_doubling_curves_pass_through_one_parameter_points():
    """MatCont's tor demo (gamma = -0.6: NS at nu = -0.5957506, PD at -0.6146817) continued in (gamma, nu);
    at gamma = -0.61 and -0.59 the one-parameter events of independent branches lie on the curves."""
    evs = {e.kind: e for e in tor_events(-0.6)}
    curves = {}
    for kind in ("neimark_sacker", "period_doubling"):
        e = evs[kind]
        curves[kind] = [continue_cycle_curve(tor, e, {**TOR, "nu": e.parameter}, ("gamma", "nu"), (-0.6, end),
                                             dp_max=2e-3, max_steps=200, box=((-0.62, -0.58), (-0.7, -0.5)))
                        for end in (-0.62, -0.58)]
        for c in curves[kind]:
            assert c.end == "box", (kind, c.end)
            assert np.max(c.condition) < 1e-8 and np.max(c.residual) < 1e-8
        if kind == "neimark_sacker":
            for c in curves[kind]:
                assert np.all((c.angles > 0) & (c.angles < np.pi))
    for g in (-0.61, -0.59):
        got = {e.kind: e for e in tor_events(g)}
        for kind in ("neimark_sacker", "period_doubling"):
            on = np.concatenate([cycle_curve_points(c, g) for c in curves[kind]])
            assert len(on) >= 1 and np.min(np.abs(on - got[kind].parameter)) < 2e-4, (kind, g, on, got[kind].parameter)


def rossler(t, y, p):
    return jnp.stack([-y[1] - y[2], y[0] + p["a"] * y[1], p["b"] + y[2] * (y[0] - p["c"])])


@pytest.mark.slow
def test_rossler_period_doubling_curve_in_b_and_c():
    """Rössler's first period doubling (a = b = 0.2, c ~ 2.83) continued in (b, c); continue_cycle at b = 0.3
    and 0.4 locates its period doubling on the curve."""
    import jax

    from helijax._bifurcation.continuation import _as_arrays
    from helijax._tangent import rk4_step

    def settle(f, p, y0, t_end, dt=1e-2):
        a = _as_arrays(p)
        n = int(round(t_end / dt))
        return np.asarray(jax.jit(lambda y: jax.lax.fori_loop(0, n, lambda i, y: rk4_step(f, 0.0, y, a, dt), y))(
            jnp.asarray(y0, float)))

    def pd_at(bv):
        p = {"a": 0.2, "b": bv, "c": 2.5}
        y = settle(rossler, p, [1.0, 1.0, 1.0], 300.0)
        br = continue_cycle(rossler, find_cycle(rossler, y, p), p, "c", (2.5, 3.6))
        return [e for e in br.events if e.kind == "period_doubling"][0]

    pd = pd_at(0.2)
    cc = continue_cycle_curve(rossler, pd, {"a": 0.2, "b": 0.2, "c": pd.parameter}, ("b", "c"), (0.2, 0.45),
                              dp_max=0.01, max_steps=200)
    assert cc.end == "box" and np.max(cc.condition) < 1e-8
    for bv in (0.3, 0.4):
        e = pd_at(bv)
        (c_on,) = cycle_curve_points(cc, bv)
        assert abs(c_on - e.parameter) < 2e-3, (bv, c_on, e.parameter)


# ---------------------------------------------------------------------------
# The native corrector: the extended system's Jacobian by central differences of the native flow's
# first derivatives, against XLA's jacfwd of jacfwd (exact for the discrete map)
# ---------------------------------------------------------------------------

CASES = {
    "neimark_sacker": (torus, event("neimark_sacker", 0.0, [1.0, 0.0, 0.0], 2 * np.pi, 0.6 * np.pi),
                       {"a": 0.0, "b": 0.0}, ("b", "a")),
    "period_doubling": (mobius, event("period_doubling", 0.0, [1.0, 0.0, 0.0], 2 * np.pi, np.pi),
                        {"a": 0.0, "b": 0.0}, ("b", "a")),
    "fold": (isola, event("fold", 0.5, [1.0, 0.0], np.pi, 0.0), {"lam": 0.5, "sig": 0.25}, ("sig", "lam")),
}


def _evaluated(kind, backend):
    """The corrector's (z, ok, k, DF, M, r) with no iteration, 1e-3 off the event in every unknown."""
    from helijax._bifurcation.continuation import _as_arrays
    from helijax._bifurcation.cycle_curves import CURVE_KINDS, _Curve, _start

    f, ev, args, pars = CASES[kind]
    a = _as_arrays(args)
    pv = np.array([float(a[pars[0]]), float(a[pars[1]])])
    cv = _Curve(f, 0.0, pars, a, CURVE_KINDS[ev.kind], S, len(ev.state), pv, np.array([0.05, 0.05]), backend)
    z, ref, c = _start(cv, ev, pv)
    z = z + 1e-3 * np.random.default_rng(1).standard_normal(len(z))
    return cv.correct(z, np.eye(cv.N)[-1], ref, c, max_iter=0)


# Tier 2: XLA's jacfwd of jacfwd compiles for 5-10 s per kind; tier 1 runs the exact curves on the native corrector.
@pytest.mark.slow
@pytest.mark.parametrize("kind", list(CASES))
def test_the_native_extended_jacobian_matches_xlas_second_derivatives(kind):
    _, _, _, DFn, Mn, rn = _evaluated(kind, "native")
    _, _, _, DFx, Mx, rx = _evaluated(kind, "xla")
    assert np.max(np.abs(Mn - Mx)) < 1e-12 * (1 + np.max(np.abs(Mx)))
    assert abs(rn - rx) < 1e-12
    # Central differences of the first derivatives: ~1e-10 relative (a change in how Newton converges,
    # not in where: the residual is exact).
    assert np.max(np.abs(DFn - DFx)) < 1e-8 * np.max(np.abs(DFx))


# Tier 2: the XLA curve compiles for 15-20 s; the native curves are the exact tests above.
@pytest.mark.slow
def test_a_curve_on_either_corrector_has_the_same_points():
    f, ev, args, pars = CASES["period_doubling"]
    cn, cx = (continue_cycle_curve(f, ev, args, pars, (0.0, -0.6), spec=S, dp_max=0.05, backend=b)
              for b in ("native", "xla"))
    assert len(cn) == len(cx) and cn.end == cx.end
    assert np.max(np.abs(np.asarray(cn.points) - np.asarray(cx.points))) < 1e-9
    assert np.max(np.abs(cn.multipliers - cx.multipliers)) < 1e-9
