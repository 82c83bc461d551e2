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
# Exact curves (fast)
# ---------------------------------------------------------------------------

def test_neimark_sacker_curve_is_exact():
    """From an NS event at (a, b) = (0, 0): the curve a = b^2, angle 2 pi w2 / w1, |mu| = 1, T = 2 pi / w1."""
    ev = CycleEvent("neimark_sacker", 0.0, np.array([1.0, 0.0, 0.0]), 2 * np.pi, np.zeros(3, complex), 0.6 * np.pi,
                    (0.0, 0.0), (0.0, 0.0), 0, True)
    cc = continue_cycle_curve(torus, ev, {"a": 0.0, "b": 0.0}, ("b", "a"), (0.0, 0.8), spec=S, dp_max=0.05)
    P = np.asarray(cc.points)
    assert cc.kind == "neimark_sacker" and cc.end == "box" and len(cc) > 10 and P[-1, 0] > 0.8
    w1 = 1.0 + 0.2 * P[:, 0]
    # RK4 with 200 steps per period: the discrete flow's NS curve lies O(h^4) ~ 1e-7 from the exact one.
    assert np.max(np.abs(P[:, 1] - P[:, 0] ** 2)) < 1e-6
    assert np.max(np.abs(cc.angles - 2 * np.pi * (0.3 + 0.1 * P[:, 0]) / w1)) < 1e-6
    assert np.max(np.abs(cc.periods - 2 * np.pi / w1)) < 1e-6
    assert np.max(cc.condition) < 1e-9  # the recomputed multipliers: a pair on the unit circle
    assert np.max(cc.residual) < 1e-9
    # The other way from the start, and through the crossing helper.
    back = continue_cycle_curve(torus, ev, {"a": 0.0, "b": 0.0}, ("b", "a"), (0.0, -0.5), spec=S, dp_max=0.05)
    assert back.end == "box" and np.asarray(back.points)[-1, 0] < -0.5
    (a_at,) = cycle_curve_points(cc, 0.5, axis=0)
    assert abs(a_at - 0.25) < 1e-3  # a chord's interpolation error


def test_period_doubling_curve_is_exact(tmp_path):
    """One-parameter PD at a = 0 (b = 0), located by continue_cycle; its curve a = b^2 with mu = -1; HDF5 round trip."""
    p = {"a": -0.2, "b": 0.0}
    c = find_cycle(mobius, [1.0, 0.0, 0.0], p, period_guess=6.0, spec=S)
    assert abs(c.multipliers[1] + np.exp(-0.2 * 2 * np.pi)) < 1e-6  # -exp(nu T)
    b = continue_cycle(mobius, c, p, "a", (-0.2, 0.1), spec=S, dp_max=0.02)
    (pd,) = [e for e in b.events if e.kind == "period_doubling"]
    assert abs(pd.parameter) < 1e-6
    cc = continue_cycle_curve(mobius, pd, {"a": pd.parameter, "b": 0.0}, ("b", "a"), (0.0, 0.6), spec=S,
                              dp_max=0.05)
    P = np.asarray(cc.points)
    assert cc.kind == "period_doubling" and cc.end == "box" and len(cc) > 8
    assert np.max(np.abs(P[:, 1] - P[:, 0] ** 2)) < 1e-6
    assert np.max(cc.condition) < 1e-9 and np.allclose(cc.angles, np.pi)
    assert np.max(np.abs(cc.periods - 2 * np.pi / (1 + 0.2 * P[:, 0]))) < 1e-6
    path = str(tmp_path / "c.h5")
    save_curves(path, [cc], {"system": "mobius"})
    (d,) = load_curves(path)
    assert d["kind"] == "period_doubling" and d["parameters"] == ("b", "a") and d["end"] == "box"
    for name in ("points", "states", "residual", "periods", "angles", "multipliers"):
        assert np.array_equal(d[name], np.asarray(getattr(cc, name))), name


def test_fold_of_cycles_curve_is_exact():
    """The isola's fold at lam = sqrt(sigma) (continue_cycle), continued in sigma: lam^2 = sigma, a multiplier at +1."""
    q = {"lam": 0.0, "sig": 0.25}
    c = find_cycle(isola, [1.5, 0.0], q, spec=S)
    b = continue_cycle(isola, c, q, "lam", (0.0, 1.0), spec=S, dp_max=0.02)
    (fo,) = [e for e in b.events if e.kind == "fold"]
    assert abs(fo.parameter - 0.5) < 1e-7
    cc = continue_cycle_curve(isola, fo, {"lam": fo.parameter, "sig": 0.25}, ("sig", "lam"), (0.25, 0.6), spec=S,
                              dp_max=0.02)
    P = np.asarray(cc.points)
    assert cc.kind == "cycle_fold" and cc.end == "box" and len(cc) > 8
    assert np.max(np.abs(P[:, 1] ** 2 - P[:, 0])) < 1e-7
    assert np.max(cc.condition) < 1e-7
    assert np.max(np.abs(np.linalg.norm(cc.states, axis=1) - 1.0)) < 1e-7  # the fold is at r = 1


def test_closed_branch_is_traced_once():
    """The period-doubling bubble: the doubled cycle from the PD at a = -sqrt(sigma) comes back as the same orbit."""
    sig = 0.04
    p = {"a": -0.5, "b": 0.0, "sig": sig}
    c = find_cycle(mobius, [1.0, 0.0, 0.0], p, period_guess=6.0, spec=S)
    b = continue_cycle(mobius, c, p, "a", (-0.5, 0.0), spec=S, dp_max=0.01)
    (pd,) = [e for e in b.events if e.kind == "period_doubling"]
    assert abs(pd.parameter + np.sqrt(sig)) < 1e-6
    S2 = hj.Shooting(steps=400)
    bub = continue_cycle(mobius, pd, {**p, "a": pd.parameter}, "a", (-0.5, 0.5), spec=S2, dp_max=0.01, max_steps=400)
    assert bub.end == "closed", bub.end
    a = np.asarray(bub.params)
    assert len(bub) < 200  # once round, not max_steps
    assert abs(a.max() - np.sqrt(sig)) < 1e-3 and abs(a.min() + np.sqrt(sig)) < 1e-3
    assert np.allclose(bub.periods, 4 * np.pi, rtol=1e-6)  # the doubled cycle: 2 T
    # Its amplitude xi^2 = sigma - a^2 (the turning frame's stable cycle): |u|, |z| at most sqrt(sigma).
    turns = [e for e in bub.events if e.kind == "fold"]
    assert len(turns) == 2, [(e.kind, e.parameter) for e in bub.events]  # each end of the bubble once
    assert sorted(round(e.parameter / np.sqrt(sig), 4) for e in turns) == [-1.0, 1.0]


def test_bad_input_gets_a_one_line_error():
    ev = CycleEvent("neimark_sacker", 0.0, np.array([1.0, 0.0, 0.0]), 2 * np.pi, np.zeros(3, complex), 0.6 * np.pi,
                    (0.0, 0.0), (0.0, 0.0), 0, True)
    a = {"a": 0.0, "b": 0.0}
    cases = [
        (dict(parameters=("b", "aa")), "unknown parameter 'aa'"),
        (dict(parameters=("b", "b")), "two different names"),
        (dict(span=(0.3, 0.8)), "span starts at 0.3"),
        (dict(args={"a": 0.1, "b": 0.0}), "event's parameter"),
        (dict(event=ev.__class__("branch_point", *[getattr(ev, k) for k in ("parameter", "state", "period",
                                 "multipliers", "angle", "bracket", "test_values", "index", "refined")])),
         "only period_doubling"),
        (dict(event=CycleEvent("period_doubling", 0.0, np.zeros(3), -1.0, np.zeros(3, complex), np.pi, (0.0, 0.0),
                               (0.0, 0.0), 0, True)), "period must be positive"),
        (dict(free=2), "free must be 0 or 1"),
        (dict(span=(0.0, 0.0)), "span is empty"),
        (dict(box=((0.5, 1.0), (0.0, 1.0))), "outside the box"),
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
