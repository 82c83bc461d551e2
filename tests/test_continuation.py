"""Continuation of equilibria: textbook bifurcations, branch identities, the helicopter, bad input."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._bifurcation.continuation import (
    ContinuationError,
    continue_all,
    continue_curve,
    continue_equilibrium,
    fold_test,
    hopf_test,
    load_curves,
    save_branches,
    save_curves,
)


def hopf_normal_form(t, y, a):
    x, z = y[0], y[1]
    r2 = x * x + z * z
    return jnp.stack([a["mu"] * x - a["w"] * z + a["s"] * x * r2, a["w"] * x + a["mu"] * z + a["s"] * z * r2])


def saddle_node(t, y, a):
    return jnp.stack([a["mu"] - y[0] ** 2])


def brusselator(t, y, p):
    x, z = y[0], y[1]
    return jnp.stack([p["a"] - (p["b"] + 1) * x + x * x * z, p["b"] * x - x * x * z])


def check_branch(f, b, args):
    """|f| < 1e-10 everywhere, eigenvalues sum to the trace, every event bracketed by its test function."""
    import equinox as eqx
    import jax

    fld = b.parameter

    def at(p):
        return {**args, fld: p} if isinstance(args, dict) else eqx.tree_at(lambda a: getattr(a, fld), args, p)

    Y, P = jnp.asarray(b.states), jnp.asarray(b.params)
    res = np.asarray(jax.vmap(lambda y, p: f(0.0, y, at(p)))(Y, P))
    assert np.max(np.abs(res)) < 1e-10
    J = np.asarray(jax.vmap(lambda y, p: jax.jacfwd(lambda v: f(0.0, v, at(p)))(y))(Y, P))
    ev = np.asarray(b.eigenvalues)
    scale = np.maximum(1.0, np.abs(J).max(axis=(1, 2)))
    assert np.all(np.abs(ev.sum(1) - np.trace(J, axis1=1, axis2=2)) < 1e-10 * scale)
    assert np.all(np.abs(ev.sum(1).imag) < 1e-10 * scale)
    for e in b.events:
        i = e.index
        test = fold_test if e.kind in ("fold", "branch_point") else hopf_test
        t0, t1 = test(ev[i]), test(ev[i + 1])
        assert t0 * t1 < 0, (e.kind, t0, t1)
        assert (float(b.params[i]), float(b.params[i + 1])) == e.bracket


@pytest.mark.parametrize("sigma,omega", [(-1.0, 1.0), (1.0, 1.0), (-1.0, 2.0), (1.0, 0.5)])
def test_hopf_normal_form(sigma, omega):
    args = {"mu": -0.5, "w": omega, "s": sigma}
    b = continue_equilibrium(hopf_normal_form, [0.0, 0.0], args, "mu", (-0.5, 0.5))
    assert b.end == "span"
    hopf = [e for e in b.events if e.kind == "hopf"]
    assert len(hopf) == 1 and hopf[0].refined
    assert abs(hopf[0].parameter) < 1e-6
    assert abs(hopf[0].frequency - omega) < 1e-6
    # Kuznetsov's l1 with <q, q> = 1: the z|z|^2 coefficient is 2 sigma in
    # the coordinate z = <p, x>, so l1 = 2 sigma / omega.
    assert abs(hopf[0].coefficient - 2 * sigma / omega) < 1e-6
    assert hopf[0].criticality == ("supercritical" if sigma < 0 else "subcritical")
    st = np.asarray(b.stable)
    assert st[np.asarray(b.params) < -1e-3].all() and not st[np.asarray(b.params) > 1e-3].any()
    check_branch(hopf_normal_form, b, args)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_saddle_node_fold(side):
    """x' = side mu - x^2: fold at mu = 0, equilibria on the side where side mu > 0, a = -side."""
    def f(t, y, a):
        return jnp.stack([side * a["mu"] - y[0] ** 2])

    b = continue_equilibrium(f, [1.0], {"mu": side}, "mu", (side, -side))
    folds = [e for e in b.events if e.kind == "fold"]
    assert len(folds) == 1 and folds[0].refined
    assert abs(folds[0].parameter) < 1e-6 and abs(float(folds[0].state[0])) < 1e-6
    # a = <w, B(v, v)>/2 with w f_mu > 0: -1 where the equilibria lie above the fold, +1 below
    assert abs(folds[0].coefficient - (-side)) < 1e-6
    # Passed the fold: the branch continues on the unstable half x < 0.
    x = np.asarray(b.states[:, 0])
    assert x.min() < -0.5 and np.all(np.asarray(b.stable) == (x > 0))
    check_branch(f, b, {"mu": side})


@pytest.mark.parametrize("a", [1.0, 1.5])
def test_brusselator_hopf(a):
    args = {"a": a, "b": 1.0}
    b = continue_equilibrium(brusselator, [a, 1.0 / a], args, "b", (1.0, 2.0 + a * a))
    hopf = [e for e in b.events if e.kind == "hopf"]
    assert len(hopf) == 1 and hopf[0].refined
    assert abs(hopf[0].parameter - (1 + a * a)) < 1e-6
    assert abs(hopf[0].frequency - a) < 1e-6  # omega_0^2 = det J = a^2 at b = 1 + a^2
    assert hopf[0].coefficient < 0  # the Brusselator's Hopf bifurcation is supercritical
    check_branch(brusselator, b, args)


@pytest.mark.slow  # a long helicopter branch, 26 s; tier 1 continues the textbook folds and Hopf points
def test_helicopter_stable_equilibrium_ends_at_folds():
    """I_x = 0.29, two I_y: E1 continued in I_z stays stable up to a fold in each direction, where it meets E2."""
    for iy, iz0 in ((0.55, 0.5), (0.8, 0.5)):
        p = hj.HeliParams(I_x=0.29, I_y=iy, I_z=iz0)
        y0 = hj.find_equilibria(p, n_starts=256).stable()[0]
        for end in (0.01, 1.0):
            b = continue_equilibrium(hj.vector_field, y0, p, "I_z", (iz0, end), ds=0.01, ds_max=0.5,
                                     max_steps=600, max_norm=200.0)
            first = b.events[0]
            assert first.kind == "fold" and first.refined
            lo, hi = b.stability_interval()
            edge = lo if end < iz0 else hi
            assert abs(edge - first.parameter) < 1e-5  # stable right up to the fold
            # E1 exists on the start's side of the fold: a < 0 for the fold below, a > 0 for the one above
            assert np.sign(first.coefficient) == (-1.0 if end < iz0 else 1.0)
            # the fold is a double zero eigenvalue of the Jacobian there
            J = np.asarray(hj.jacobian(hj.vector_field, first.state, p.replace(I_z=first.parameter)))
            assert np.min(np.abs(np.linalg.eigvals(J))) < 1e-6 * np.abs(J).max()
            check_branch(hj.vector_field, b, p)


def test_continue_all_batched_matches_single():
    args = {"mu": 1.0}
    out = continue_all(saddle_node, jnp.array([[1.0], [-1.0], [0.5]]), args, "mu", (1.0, -1.0))
    assert isinstance(out[2], str) and "not an equilibrium" in out[2]
    # Every lane of the batch is the branch its start gives alone: parameters, states and events.
    for lane, start in ((0, 1.0), (1, -1.0)):
        single = continue_equilibrium(saddle_node, [start], args, "mu", (1.0, -1.0))
        assert len(out[lane].params) == len(single.params)
        np.testing.assert_allclose(out[lane].params, single.params, atol=1e-12)
        np.testing.assert_allclose(out[lane].states, single.states, atol=1e-12)
        assert [e.kind for e in out[lane].events] == [e.kind for e in single.events]
    assert [e.kind for e in out[0].events] == ["fold"]
    # the x = -1 start is unstable and runs toward mu = -1 without meeting a fold... the other way:
    assert not np.asarray(out[1].stable)[0]


def test_fold_curve_of_saddle_node_family(tmp_path):
    """x' = mu - nu x - x^2 folds where mu = -nu^2/4: the curve continued in nu lies on it."""
    def f(t, y, a):
        return jnp.stack([a["mu"] - a["nu"] * y[0] - y[0] ** 2])

    args = {"mu": 1.0, "nu": 0.0}
    b = continue_equilibrium(f, [1.0], args, "mu", (1.0, -1.0))
    fold = b.events[0]
    c = continue_curve(f, fold, {**args, "mu": fold.parameter}, ("nu", "mu"), (0.0, 1.0), free=0,
                       ds=0.01, ds_max=0.05)
    pts = np.asarray(c.points)
    assert len(pts) > 10 and pts[:, 0].max() >= 1.0
    assert np.max(np.abs(pts[:, 1] + pts[:, 0] ** 2 / 4)) < 1e-8
    save_curves(str(tmp_path / "c.h5"), [c])
    back = load_curves(str(tmp_path / "c.h5"))
    assert back[0]["kind"] == "fold" and back[0]["parameters"] == ("nu", "mu")
    assert np.array_equal(back[0]["points"], pts)
    save_branches(str(tmp_path / "b.h5"), [b])
    import json

    import h5py

    with h5py.File(tmp_path / "b.h5", "r") as h:  # the branch file holds the branch, read back
        g = h["branch_000"]
        assert g.attrs["parameter"] == "mu" and g.attrs["end"] == b.end
        np.testing.assert_array_equal(g["params"][()], np.asarray(b.params))
        np.testing.assert_array_equal(g["states"][()], np.asarray(b.states))
        assert [e["kind"] for e in json.loads(g.attrs["events_json"])] == ["fold"]


@pytest.mark.parametrize("kwargs,match", [
    (dict(parameter="I_q"), "unknown parameter 'I_q'"),
    (dict(span=(0.5, 0.5)), "span is empty"),
    (dict(y0=np.ones(5)), "not an equilibrium"),
])
def test_bad_input_one_line(kwargs, match):
    p = hj.HeliParams(I_x=0.29, I_y=0.55, I_z=0.5)
    call = dict(f=hj.vector_field, y0=np.zeros(5), args=p, parameter="I_z", span=(0.5, 0.6))
    call.update(kwargs)
    with pytest.raises(ContinuationError, match=match) as exc:
        continue_equilibrium(**call)
    assert "\n" not in str(exc.value)


def test_unknown_dict_key_suggests():
    with pytest.raises(ContinuationError, match="did you mean 'mu'"):
        continue_equilibrium(saddle_node, [1.0], {"mu": 1.0}, "mux", (1.0, 0.0))


# Tier 2: 9 s; tier 1 covers continue_all in test_continue_all_batched_matches_single and the CLI's errors below.
@pytest.mark.slow
def test_cli_continue_json_and_branches_file(tmp_path, capsys):
    import json

    import h5py

    from helijax.cli import main

    out = tmp_path / "b.h5"
    rc = main(["continue", "--I_x", "0.29", "--I_y", "0.55", "--I_z", "0.5", "--parameter", "I_z",
               "--span", "0.25", "0.6", "--stable-only", "--n-starts", "128", "--json", "--out", str(out)])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    (eq,) = res["equilibria"]
    assert eq["label"].startswith("stable") and len(eq["branches"]) == 2
    p = hj.HeliParams(I_x=0.29, I_y=0.55)
    for b in eq["branches"]:
        fold = [e for e in b["events"] if e["kind"] == "fold"][0]
        J = np.asarray(hj.jacobian(hj.vector_field, np.asarray(fold["state"]), p.replace(I_z=fold["parameter"])))
        assert np.min(np.abs(np.linalg.eigvals(J))) < 1e-6 * np.abs(J).max()
        assert b["max_residual"] < 1e-10
    with h5py.File(out) as h:
        assert h.attrs["helijax_format"] == "helijax-branches-1" and len(h) == 2


@pytest.mark.parametrize("argv,match", [
    (["--parameter", "I_q", "--span", "0.2", "0.6"], "unknown parameter 'I_q'"),
    (["--parameter", "I_z", "--span", "0.5", "0.5"], "span is empty"),
    (["--parameter", "I_z", "--span", "0.2", "0.6", "--y0", "1", "1", "1", "1", "1"], "not an equilibrium"),
    (["--parameter", "I_z", "--span", "0.6", "0.9"], "outside --span"),
])
def test_cli_continue_bad_input(argv, match, capsys):
    from helijax.cli import main

    rc = main(["continue", "--I_y", "0.55", "--I_z", "0.5", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and err.count("\n") == 1


def test_overlay_draws_curves_on_the_map(tmp_path):
    pytest.importorskip("matplotlib")
    import xarray as xr

    from helijax import plot
    from helijax._bifurcation.continuation import Curve

    iy = np.linspace(0.3, 0.9, 4)
    ds = xr.Dataset({"regime": (("I_y", "I_z"), np.zeros((4, 4), np.int8),
                                {"flag_values": np.arange(7, dtype=np.int8), "flag_meanings": hj.Regime.flag_meanings()})},
                    coords={"I_y": iy, "I_z": iy})
    pts = np.stack([iy, 0.5 * iy], 1)
    c = Curve("fold", ("I_z", "I_y"), jnp.asarray(pts), jnp.zeros((4, 5)), jnp.zeros(4), "box")
    fig = plot.regime_map(ds)
    plot.draw_curves(fig.axes[0], [c], "I_y", "I_z")
    (line,) = [ln for ln in fig.axes[0].lines if ln.get_label() != "sample points"]
    assert np.allclose(line.get_xdata(), pts[:, 1]) and np.allclose(line.get_ydata(), pts[:, 0])  # transposed
    assert "fold curve" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    save_curves(str(tmp_path / "c.h5"), [c])
    assert load_curves(str(tmp_path / "c.h5"))[0]["parameters"] == ("I_z", "I_y")


def test_hopf_curve_of_the_brusselator():
    """The Brusselator's Hopf point continued in a: the curve b = 1 + a^2."""
    args = {"a": 1.0, "b": 1.0}
    b = continue_equilibrium(brusselator, [1.0, 1.0], args, "b", (1.0, 3.0))
    hopf = [e for e in b.events if e.kind == "hopf"][0]
    c = continue_curve(brusselator, hopf, {**args, "b": hopf.parameter}, ("a", "b"), (1.0, 2.0), free=0,
                       ds=0.01, ds_max=0.05)
    pts = np.asarray(c.points)
    assert c.end == "box" and pts[:, 0].min() <= 1.0 + 1e-12 and pts[:, 0].max() >= 2.0
    assert np.max(np.abs(pts[:, 1] - 1 - pts[:, 0] ** 2)) < 1e-8


def test_hopf_found_beside_a_slow_real_eigenvalue():
    """A complex pair crossing next to a real eigenvalue -0.02: the mixed pair sums must not hide the Hopf point."""
    def f(t, y, a):
        return jnp.concatenate([hopf_normal_form(t, y[:2], a), -0.02 * y[2:]])

    args = {"mu": -0.5, "w": 6.5, "s": -1.0}
    b = continue_equilibrium(f, [0.0, 0.0, 0.0], args, "mu", (-0.5, 0.5))
    (hopf,) = [e for e in b.events if e.kind == "hopf"]
    assert hopf.refined and abs(hopf.parameter) < 1e-6 and abs(hopf.frequency - 6.5) < 1e-6
    check_branch(f, b, args)
