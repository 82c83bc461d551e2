"""Sweeps of fields other than the helicopter's: Lorenz, the double-well Duffing oscillator, a user's linear field.

Each is checked against what is known without helijax: Lorenz's divergence (the spectrum's sum),
its literature L1, the Duffing wells' basins counted by brute force, a linear field's eigenvalues.
"""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import helijax as hj
from _attractor_systems import duffing_ends_right
from _procs import wait_for_lines
from helijax._analysis.stats import wilson
from helijax.models import DuffingParams, lorenz

# (sigma, rho) with the classic point (10, 28) on the grid; long enough for L1 to 0.5 %.
LORENZ_SCRIPT = """
import helijax as hj


def build(resolution=None):
    return hj.SweepSpec("lorenz", model="helijax.models:lorenz",
                        axes=(hj.Axis.of("sigma", [5.0, 10.0, 15.0]), hj.Axis.of("rho", [20.0, 28.0, 40.0])),
                        y0=(1.0, 1.0, 1.0), k=3, dt=0.005, t_transient=50.0, t_measure=2000.0, t_renorm=0.1,
                        n_blocks=20, tile_size=1)


if __name__ == "__main__":
    raise SystemExit(hj.sweep_main(build, script=__file__))
"""
#: Sprott, Chaos and Time-Series Analysis (2003), Table A.1: Lorenz at (10, 28, 8/3).
LORENZ_L1 = 0.9056


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "helijax.cli", *args], capture_output=True, text=True,
                          timeout=600, **kw)


@pytest.fixture(scope="module")
def lorenz_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("lorenz")
    script = d / "lorenz.py"
    script.write_text(LORENZ_SCRIPT)
    out = d / "full.h5"
    r = _run("run", str(script), "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    return script, out


@pytest.mark.slow  # tier 2 (README): a `helijax run` subprocess
def test_lorenz_map_through_helijax_run_is_right_and_loads_in_xarray(lorenz_file):
    _, out = lorenz_file
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.lyapunov.dims == ("sigma", "rho", "exponent") and list(ds.state.values) == ["x", "y", "z"]
    lam, se = ds.lyapunov.values, ds.lyapunov_stderr.values
    # The divergence is -(sigma + 1 + beta) everywhere, so the full spectrum sums to it. RK4's
    # Jacobian determinant differs from exp(trace dt) by O((|trace| dt)^5) per step: 1e-5 relative
    # at dt = 0.005 bounds it with room (measured: 5e-7), and a wrong tangent step misses by O(1).
    trace = -(ds.sigma.values[:, None] + 1.0 + 8.0 / 3.0) * np.ones((1, 3))
    np.testing.assert_allclose(lam.sum(-1), trace, rtol=1e-5)
    # L1 at (10, 28) against the literature, within three standard errors of its block means.
    l1, s1 = lam[1, 1, 0], se[1, 1, 0]
    assert 0 < s1 < 0.01 and abs(l1 - LORENZ_L1) <= 3 * s1, (l1, s1)
    assert int(ds.regime.values[1, 1]) == hj.Regime.CHAOTIC
    # rho = 20 < 24.06 from (1, 1, 1): the orbit settles on C+ or C-, a sink.
    assert np.all(ds.regime.values[:, 0] == hj.Regime.SINK)
    assert ds.attrs["sweep_name"] == "lorenz" and '"model": "helijax.models:lorenz"' in ds.attrs["config_json"]


@pytest.mark.slow  # tier 2 (README): subprocess runs and a kill
def test_lorenz_sweep_survives_sigkill_and_resumes_bit_identical(lorenz_file, tmp_path):
    script, full = lorenz_file
    killed = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, str(script), "--out", str(killed), "--no-progress", "--log-level", "tiles"],
                            stderr=subprocess.PIPE, text=True)
    wait_for_lines(proc, 3)  # 9 tiles of one point each: kill after the third is journalled
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    r = _run("run", str(script), "--out", str(killed), "--resume", "--no-progress", "--log-level", "tiles")
    assert r.returncode == 0, r.stderr
    resumed = sum("done" in line for line in r.stderr.splitlines())
    assert 0 < resumed <= 6
    a, b = hj.load(killed), hj.load(full)
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        assert a[v].values.tobytes() == b[v].values.tobytes(), v


# Tier 2: 12 s; tier 1 covers Duffing's basin fractions in tests/test_attractors.py (test_duffing_basin_fractions_match_brute_force).
@pytest.mark.slow
def test_duffing_basin_map_fractions_agree_with_brute_force_and_store_the_entropy(tmp_path):
    spec = hj.SweepSpec("duffing", model="helijax.models:duffing",
                        axes=(hj.Axis.linspace("x", -2.0, 2.0, 24), hj.Axis.linspace("v", -2.0, 2.0, 24)),
                        equilibria={"left": (-1.0, 0.0), "right": (1.0, 0.0)}, k=2, dt=0.01, t_transient=100.0,
                        t_measure=200.0, t_renorm=0.1, n_blocks=20)
    out = tmp_path / "duffing.h5"
    hj.run_sweep(spec, str(out), progress=False)
    ds = hj.load(out)
    eq = ds.equilibrium.values
    assert set(np.unique(eq)) == {0, 1}  # every start of this grid ends in a well
    n, right = eq.size, int((eq == 1).sum())
    lo, hi = wilson(right, n)
    # Brute force: 400 independent random starts in the same box, integrated on their own.
    starts = np.random.default_rng(5).uniform(-2.0, 2.0, (400, 2))
    ends_right = duffing_ends_right(starts, DuffingParams().delta, 300.0, 0.01)
    blo, bhi = wilson(int(ends_right.sum()), len(starts))
    share, bshare = right / n, ends_right.mean()
    assert lo <= bshare <= hi and blo <= share <= bhi, (share, (lo, hi), bshare, (blo, bhi))
    # The grid's own cells, brute-forced at their centres, agree cell for cell.
    grid = np.stack(np.meshgrid(ds.x.values, ds.v.values, indexing="ij"), -1).reshape(-1, 2)
    np.testing.assert_array_equal(duffing_ends_right(grid, DuffingParams().delta, 300.0, 0.01), (eq == 1).ravel())
    # The spiral basins interleave: a boundary exists and its entropy is stored, in (0, log 2].
    sb, sbb = float(ds.basin_entropy), float(ds.boundary_basin_entropy)
    assert 0.0 < sb <= sbb <= np.log(2) + 1e-12 and int(ds.basin_boundary_boxes) > 0
    assert list(ds.state.values) == ["x", "v"] and ds.x.attrs["long_name"] == "initial position"


def test_a_users_linear_field_has_its_eigenvalues_as_exponents(tmp_path):
    """dy/dt = A y with A = [[a, 1], [0, -2]]: the exponents are the eigenvalues a and -2, in descending order."""
    @jax.tree_util.register_dataclass
    @dataclasses.dataclass(frozen=True)
    class P:
        a: float = -0.5

    def field(t, y, p):
        return jnp.stack([p.a * y[0] + y[1], -2.0 * y[1]])

    model = hj.Model("linear", field, P(), ("u", "w"))
    spec = hj.SweepSpec("lin", model=model, axes=(hj.Axis.of("a", [-3.0, -1.0, -0.5]),), y0=(1.0, 1.0), k=2,
                        dt=0.01, t_transient=0.0, t_measure=100.0, t_renorm=0.1, n_blocks=10, early_exit=False)
    out = tmp_path / "lin.h5"
    hj.run_sweep(spec, str(out), progress=False)
    ds = hj.load(out)
    want = np.sort(np.stack([ds.a.values, np.full(3, -2.0)], -1), axis=-1)[:, ::-1]
    # Over 100 s the O(1/T) bias of the initial frame (at a = -3 the eigenvectors are 45 degrees apart:
    # 0.065 over 20 s measured, so ~0.013 here) stays below 0.02; a wrong eigenvalue or order does not.
    np.testing.assert_allclose(ds.lyapunov.values, want, atol=0.02)
    assert list(ds.regime.values) == [hj.Regime.SINK] * 3
    # Without an import path the model runs here, and is refused where it would have to travel.
    from helijax._sweep.dask import spec_to_json

    with pytest.raises(hj.SweepError, match="model 'linear' has no import path"):
        spec_to_json(spec)


def test_an_orbit_sitting_on_a_saddle_is_not_called_chaotic(tmp_path):
    # Lorenz's origin is a saddle: from it, L1 > 0 is its unstable eigenvalue, not chaos.
    spec = hj.SweepSpec("origin", model=lorenz, axes=(hj.Axis.of("rho", [28.0]),), k=3, dt=0.01,
                        t_transient=10.0, t_measure=50.0, t_renorm=0.1, n_blocks=5)
    out = tmp_path / "o.h5"
    hj.run_sweep(spec, str(out), progress=False)
    ds = hj.load(out)
    assert float(ds.lyapunov.values[0, 0]) > 5 and int(ds.regime.values[0]) == hj.Regime.UNDETERMINED


def _shape_field(t, y, p):
    return y[:2]


@pytest.mark.parametrize("make, match", [
    (lambda: hj.SweepSpec("x", model=lorenz, axes=(hj.Axis.of("I_y", [0.1]),)),
     r"unknown axis 'I_y': not a parameter or state component of model 'lorenz' \(parameters \['sigma', 'rho', "
     r"'beta'\], states \['x', 'y', 'z'\]\)"),
    (lambda: hj.SweepSpec("x", model=lorenz, axes=(hj.Axis.of("rh0", [20.0]),)), r"unknown axis 'rh0' \(did you mean 'rho'"),
    (lambda: hj.SweepSpec("x", model="nowhere.models:lorenz", axes=(hj.Axis.of("rho", [20.0]),)),
     r"model 'nowhere.models:lorenz' cannot be imported: ModuleNotFoundError: No module named 'nowhere'"),
    (lambda: hj.SweepSpec("x", model="helijax.models:lorenzz", axes=(hj.Axis.of("rho", [20.0]),)),
     r"module 'helijax.models' has no attribute 'lorenzz'"),
    (lambda: hj.SweepSpec("x", model="lorenz", axes=(hj.Axis.of("rho", [20.0]),)), r"its import path 'module:attribute'"),
    (lambda: hj.Model("m", _shape_field, lorenz.params, ("x", "y", "z")),
     r"model 'm': field returns shape \(2,\), but the model names 3 state components"),
    (lambda: hj.SweepSpec("x", model=lorenz, axes=(hj.Axis.of("rho", [20.0]),), params={"sigma": "ten"}),
     r"parameter 'sigma' of model 'lorenz' must be a finite float, got 'ten'"),
    (lambda: hj.SweepSpec("x", model=lorenz, axes=(hj.Axis.of("rho", [20.0]),), params={"gamma": 1.0}),
     r"model 'lorenz' has no parameter 'gamma'"),
    (lambda: hj.SweepSpec("x", model=lorenz, axes=(hj.Axis.of("rho", [20.0]),), y0=(1.0, 1.0)),
     r"y0"),
    (lambda: hj.SweepSpec("x", model=lorenz, axes=(hj.Axis.of("rho", [20.0]),), ensemble=hj.Ensemble(4, components=["omega_x"])),
     r"unknown ensemble component 'omega_x'.*choose from \('x', 'y', 'z'\)"),
])
def test_bad_model_input_is_one_line_before_any_run(make, match):
    with pytest.raises(hj.SweepError, match=match) as info:
        make()
    assert "\n" not in str(info.value)


def test_a_parameter_that_is_not_a_float_cannot_be_swept():
    @jax.tree_util.register_dataclass
    @dataclasses.dataclass(frozen=True)
    class P:
        a: float = 1.0
        mode: str = dataclasses.field(default="fast", metadata={"static": True})

    model = hj.Model("m", lambda t, y, p: -p.a * y, P(), ("u",))
    assert model.param_names == ("a",)
    with pytest.raises(hj.SweepError, match=r"parameter 'mode' of model 'm' is not a float \(its default is str\)"):
        hj.SweepSpec("x", model=model, axes=(hj.Axis.of("a", [1.0]),), params={"mode": "slow"}, k=1)
    with pytest.raises(hj.SweepError, match="unknown axis 'mode'"):
        hj.SweepSpec("x", model=model, axes=(hj.Axis.of("mode", [1.0]),))


def test_the_helicopter_config_is_as_files_have_always_stored_it():
    """Files written before models were pluggable resume: the helicopter's config has no new key."""
    spec = hj.SweepSpec("h", axes=(hj.Axis.of("I_y", [0.2, 0.3]),), params={"I_x": 0.29})
    c = spec.config()
    assert c["model"] == "helicopter-eq12" and "state_names" not in c and c["y0"] == [0.0] * 5 and c["k"] == 5
    assert spec.model is hj.models.helicopter and spec.evidence_observable == "omega_x"
    assert spec.benettin().norm_dims == 3


def test_example_scripts_build_and_name_their_models():
    from helijax._sweep.scripts import load_sweep_script
    from helijax._report.jobs import sweeps_dir

    for name, model in [("lorenz_map", "lorenz"), ("duffing_basin", "duffing"), ("lorenz_ensemble", "lorenz")]:
        spec = load_sweep_script(str(sweeps_dir() / "examples" / f"{name}.py"))(4)
        assert spec.model.name == model and spec.config()["model"] == f"helijax.models:{model}"


