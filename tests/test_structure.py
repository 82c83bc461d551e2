"""The structure's contracts: one error base, the exit and solver enums, the per-point regime
kernel, derived values with one home, results rebuilt rather than mutated."""

import dataclasses

import h5py
import numpy as np
import pytest

import helijax as hj
from helijax import _engine
from helijax._native import kernel as _native
from helijax._lyapunov import REFINE_FACTOR, summarise
from helijax._store import stored_config

R = hj.Regime


def test_every_helijax_error_derives_from_one_base_and_keeps_its_builtin():
    assert issubclass(hj.SweepError, hj.HelijaxError) and issubclass(hj.SweepError, ValueError)
    assert issubclass(hj.ClusterError, hj.HelijaxError) and issubclass(hj.ClusterError, OSError)
    with pytest.raises(hj.HelijaxError, match="k must be an integer in 2..5"):
        hj.SweepSpec("x", axes=(hj.Axis.of("I_x", [0.2]),), k=1)


def test_exit_codes_are_the_native_kernels():
    # The native template (issue 11's file) writes bare integers; they must mean what Exit says.
    assert (_native.EXIT_NONE, _native.EXIT_SINK, _native.EXIT_UNBOUNDED) == (
        hj.Exit.FULL_RUN, hj.Exit.EQUILIBRIUM, hj.Exit.UNBOUNDED_EARLY)
    assert hj.Exit.flag_attrs() == {"flag_values": [0, 1, 2], "flag_meanings": "full_run equilibrium unbounded_early"}


def test_solver_enum_parses_names_and_refuses_others():
    assert hj.Solver.parse("dopri8") is hj.Solver.DOPRI8 and hj.Solver.parse(hj.Solver.RK4) is hj.Solver.RK4
    assert not hj.Solver.RK4.adaptive and hj.Solver.TSIT5.adaptive
    with pytest.raises(ValueError, match=r"unknown solver 'euler'; choose one of \['dopri5', 'dopri8', 'rk4', 'tsit5'\]"):
        hj.Solver.parse("euler")


def test_benettin_is_the_home_of_t_block_and_the_refined_step():
    b = hj.Benettin(dt=2e-3, t_measure=200.0, n_blocks=20)
    assert b.t_block == 10.0 and b.refined(0) is b
    assert b.refined(2).dt == 2e-3 / REFINE_FACTOR**2 and b.refined(2).t_block == b.t_block
    spec = hj.SweepSpec("x", axes=(hj.Axis.of("I_x", [0.2]),), dt=2e-3, refine=2)
    assert spec.benettin(2).dt == b.refined(2).dt


def _result(logs_per_block, norms, t_block, status=0, final=None):
    """A one-lane result from per-block log-growth sums: exponents known exactly."""
    logs = np.asarray(logs_per_block, float)[None]
    nb = logs.shape[1]
    final = np.zeros((1, 5)) if final is None else np.asarray(final, float)[None]
    spec = hj.Benettin(dt=t_block, t_transient=0.0, t_measure=nb * t_block, t_renorm=t_block, n_blocks=nb)
    return summarise(logs, np.asarray(norms, float)[None], np.array([status]), final, np.array([1.0]), spec,
                     blocks_used=np.array([nb]))


def test_result_carries_t_block_and_its_measuring_time():
    r = _result(np.tile([-0.5 * 25.0, -1.0 * 25.0], (20, 1)), np.ones(20), 25.0)
    assert r.t_block == 25.0 and r.t_measure == 500.0
    np.testing.assert_allclose(r.exponents[0], [-0.5, -1.0])


@pytest.mark.parametrize("rates, norms, expected", [
    ((-0.5, -1.0), np.ones(20), R.SINK),
    ((0.0, -1.0), np.ones(20), R.PERIODIC),
    ((0.0, 0.0), np.ones(20), R.QUASI_PERIODIC),
    ((0.8, 0.0), np.ones(20), R.CHAOTIC),
    # |omega| rising linearly, L1 = 0: an unbounded spin-up, not a cycle.
    ((0.0, -1.0), 1.0 + 3.0 * np.arange(20), R.UNBOUNDED),
])
def test_classify_reads_everything_from_the_result(rates, norms, expected):
    t_block = 25.0
    # Block exponents scatter by +-0.01 around the rate: a standard error of ~0.002.
    wiggle = 0.01 * np.where(np.arange(20) % 2, 1.0, -1.0)[:, None]
    r = _result((np.asarray(rates)[None, :] + wiggle) * t_block, norms, t_block)
    assert int(hj.classify(r)[0]) == expected
    # The same blocks read as 10x longer: the band 3/T shrinks, the labels of clear cases stay.
    assert int(hj.classify(_result((np.asarray(rates)[None, :] + wiggle) * 250.0, norms, 250.0))[0]) == expected


def test_classify_marks_failed_lanes_and_needs_two_exponents():
    r = _result(np.zeros((20, 2)), np.ones(20), 25.0, status=int(hj.Status.NONFINITE))
    assert int(hj.classify(r)[0]) == R.DIVERGED
    one = _result(np.zeros((20, 1)), np.ones(20), 25.0)
    with pytest.raises(ValueError, match="k must be an integer in 2..1 .regimes need L1 and L2"):
        hj.classify(one)


def test_regime_outputs_name_the_equilibrium_reached():
    E = np.array([[1.0, 2.0, 3.0, 0.1, 0.2], [-1.0, 0.0, 0.0, 0.0, 0.0]])
    logs = np.tile([-0.5 * 25.0, -1.0 * 25.0], (20, 1))
    at_second = _result(logs, np.ones(20), 25.0, final=E[1] + 1e-9)
    out = hj.regime_outputs(at_second, equilibria={"A": E[0], "B": E[1]})
    assert int(out["regime"][0]) == R.SINK and int(out["equilibrium"][0]) == 1
    assert float(out["omega_growth"][0]) == pytest.approx(0.0, abs=1e-12)
    # Near an equilibrium but not a sink (L1 = 0): not "reached".
    cycle = _result(np.tile([0.0, -25.0], (20, 1)), np.ones(20), 25.0, final=E[1])
    assert int(hj.regime_outputs(cycle, equilibria=E)["equilibrium"][0]) == -1
    assert int(hj.regime_outputs(at_second)["equilibrium"][0]) == -1


def test_sweep_outputs_are_the_per_point_kernel(tmp_path):
    """A sweep's stored regime/equilibrium/growth are hj.regime_outputs of the core engine's result."""
    spec = hj.SweepSpec("s", axes=(hj.Axis.of("omega_x", [0.0, 35.0]),), k=2, dt=2e-3, t_transient=20.0,
                        t_measure=20.0, equilibria={"origin": (0.0,) * 5}, early_exit=False)
    out = str(tmp_path / "s.h5")
    hj.run_sweep(spec, out, progress=False)
    ds = hj.load(out)
    y0, _ = spec.point_inputs(np.arange(2))
    r = hj.lyapunov_batch(hj.vector_field, y0, hj.HeliParams(), k=2, spec=spec.benettin())
    ref = hj.regime_outputs(r, spec.equilibria)
    np.testing.assert_array_equal(ds.regime.values, np.asarray(ref["regime"]))
    np.testing.assert_array_equal(ds.equilibrium.values, np.asarray(ref["equilibrium"]))
    np.testing.assert_array_equal(ds.omega_growth.values, np.asarray(ref["omega_growth"]))
    assert ds.exit.attrs["flag_meanings"] == hj.Exit.flag_meanings()


def test_fill_sinks_returns_a_new_result_and_leaves_its_input_alone():
    """Lanes that converged get the Jacobian's eigenvalues in a new result; the input is not touched."""
    p = hj.HeliParams()
    E1 = np.asarray(hj.find_equilibria(p).stable())[0]
    # t_measure = 20 s: E1's slowest rate -1.29 is below -2 * 3 / t_measure, so the eigenvalues are accepted.
    spec = hj.Benettin(dt=1e-3, t_transient=1.0, t_measure=20.0, n_blocks=2, norm_dims=3)
    y0 = np.stack([E1, E1])
    r = hj.lyapunov_batch(hj.vector_field, y0, p, k=2, spec=spec, backend="xla")
    before = {f.name: np.array(getattr(r, f.name)) for f in dataclasses.fields(r) if f.name != "benettin"}
    new = _engine._fill_sinks(hj.vector_field, r, np.zeros(2), np.array([1]), p, None, 2, spec, 0.0, "float64",
                              hj.EarlyExit(), None, y0)
    assert new is not r and new.benettin == r.benettin
    for name, v in before.items():
        np.testing.assert_array_equal(getattr(r, name), v, err_msg=name)
    ev = np.sort(np.linalg.eigvals(np.asarray(hj.jacobian(hj.vector_field, E1, p))).real)[::-1][:2]
    np.testing.assert_allclose(new.exponents[1], ev, rtol=1e-9)
    np.testing.assert_array_equal(new.exponents[0], r.exponents[0])
    assert new.stderr[1, 0] == 0.0


def test_stored_config_reads_helijax_files_only(tmp_path):
    assert stored_config(tmp_path / "missing.h5") is None
    (tmp_path / "text.h5").write_text("not hdf5")
    assert stored_config(tmp_path / "text.h5") is None
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["config_json"] = "{}"
    assert stored_config(tmp_path / "other.h5") is None


def test_runs_resume_skips_the_same_config_and_refuses_another(tmp_path):
    spec = hj.RunsSpec("r", runs=(hj.Run("a"),), t1=1.0, n_save=3, lyapunov=None)
    out = str(tmp_path / "r.h5")
    hj.run_spec(spec, out, progress=False)
    assert stored_config(out)["solver"] == "dopri8"
    with pytest.raises(hj.SweepError, match="exists; pass --resume"):
        hj.run_spec(spec, out, progress=False)
    assert hj.run_spec(spec, out, resume=True, progress=False)["points"] == 0
    with pytest.raises(hj.SweepError, match="holds runs of a different config"):
        hj.run_spec(dataclasses.replace(spec, t1=2.0), out, resume=True, progress=False)


def test_classify_refuses_a_t_measure_other_than_the_results():
    r = _result(np.tile([-0.5 * 25.0, -1.0 * 25.0], (20, 1)), np.ones(20), 25.0)
    assert int(hj.classify(r, 500.0)[0]) == R.SINK
    with pytest.raises(ValueError, match="not the result's own t_measure=500.0"):
        hj.classify(r, 200.0)


def test_times_from_the_systems_own_scale_are_rounded_with_a_note():
    """A user's dt = period / 200 (here a period of 1.37): the defaults adapt, and say so."""
    dt = 1.37 / 200
    with pytest.warns(UserWarning, match=r"t_renorm 0.1 rounded to 0.10275 \(15 x dt\); t_measure 500 rounded to "
                                         r"500.187 \(1217 x 4 t_renorm\)"):
        r = hj.lyapunov_spectrum(lambda t, y, a: -y, np.ones(2), dt=dt, t_transient=0.0, t_measure=None, n_blocks=4)
    b = r.benettin
    assert b.steps_per_renorm == 15 and b.t_renorm == 15 * dt and "t_measure 500 rounded" in b.note
    assert b.t_measure == pytest.approx(500.0, rel=0.01) and b.t_block * 4 == pytest.approx(b.t_measure)
    np.testing.assert_allclose(r.exponents, [-1.0, -1.0], atol=1e-6)
    # Given times are rounded too, by default, and recorded; refused where asked; renorm_steps is exact.
    with pytest.raises(ValueError, match=r"t_renorm=0.1 is not a whole number of dt.*round_times=True rounds it"):
        hj.lyapunov_spectrum(lambda t, y, a: -y, np.ones(2), dt=dt, t_renorm=0.1, round_times=False)
    with pytest.warns(UserWarning, match=r"t_renorm 0.1 rounded to 0.10275"):
        r1 = hj.lyapunov_spectrum(lambda t, y, a: -y, np.ones(2), dt=dt, t_transient=0.0, t_measure=20.0,
                                  t_renorm=0.1, n_blocks=4)
    assert r1.benettin.t_renorm == 15 * dt and "t_measure 20 rounded" in r1.benettin.note
    r2 = hj.lyapunov_spectrum(lambda t, y, a: -y, np.ones(2), dt=dt, t_transient=0.0, t_measure=100 * 14 * dt,
                              renorm_steps=14, n_blocks=4)
    assert r2.benettin.t_renorm == 14 * dt and r2.benettin.note == ""
    rr = hj.Benettin.from_times(dt, 10.0, 100.0, 0.1, 4, round_times=True)
    assert rr.steps_per_renorm == 15 and rr.transient_steps == 1460 and "t_transient 10 rounded" in rr.note
    # Whole times are left exactly as given (the same bits as Benettin(...)).
    assert hj.Benettin.from_times(2e-3, 500.0, 500.0, 0.1, 20) == hj.Benettin(2e-3, 500.0, 500.0, 0.1, 20)


def test_a_field_that_branches_in_python_gets_a_helijax_error():
    def field(t, y, a):
        if y[0] > 0:
            return -y
        return y

    for call in (lambda: hj.lyapunov_spectrum(field, np.ones(2), t_transient=0.0, t_measure=1.0, n_blocks=2),
                 lambda: hj.lyapunov_batch(field, np.ones((2, 2)), spec=hj.Benettin(t_transient=0.0, t_measure=1.0,
                                                                                   n_blocks=2))):
        with pytest.raises(hj.FieldError, match=r"^vector field 'field' uses the traced state .* jnp.where.* "
                                                r"jax.lax.cond") as info:
            call()
        assert "\n" not in str(info.value)


def test_a_sweep_rounds_its_times_when_asked_and_records_it(tmp_path):
    dt = 1.37 / 200
    ax = (hj.Axis.of("I_x", [0.2]),)
    with pytest.raises(hj.SweepError, match="t_renorm=0.1 is not a whole number of dt"):
        hj.SweepSpec("s", axes=ax, dt=dt, t_transient=1.0, t_measure=2.0, n_blocks=2, round_times=False)
    # By default the times are rounded where needed, and the config says so.
    default = hj.SweepSpec("s", axes=ax, dt=dt, t_transient=1.0, t_measure=2.0, n_blocks=2, refine=0)
    assert default.round_times is True and "t_renorm 0.1 rounded" in default.config()["time_note"]
    assert dataclasses.replace(default, name="t").config()["time_note"] == default.time_note  # kept by a rebuild
    spec = hj.SweepSpec("s", axes=ax, dt=dt, t_transient=1.0, t_measure=2.0, n_blocks=2, round_times=True, refine=0)
    assert spec.benettin().steps_per_renorm == 15 and "t_renorm 0.1 rounded" in spec.time_note
    assert dataclasses.replace(spec, tile_size=1).benettin() == spec.benettin()  # rounded once, then whole
    from helijax._sweep.dask import spec_from_json, spec_to_json

    assert spec_from_json(spec_to_json(spec)) == spec  # what a Dask worker rebuilds
    out = str(tmp_path / "s.h5")
    hj.run_sweep(spec, out, progress=False)
    cfg = stored_config(out)
    assert cfg["round_times"] is True and cfg["t_renorm"] == spec.t_renorm and "rounded" in cfg["time_note"]
    # Whole times: the config is what it always was (old files still resume).
    assert "round_times" not in hj.SweepSpec("s", axes=ax).config()


def test_the_facade_has_no_stray_public_names():
    """Every public name of ``helijax`` is one it means to export (no ``annotations`` from a __future__ import)."""
    import types

    # Submodules that a process imported (helijax.cli, helijax.plot, helijax.sweeps) are attributes, not exports.
    public = {n for n in dir(hj) if not n.startswith("_") and (not isinstance(getattr(hj, n), types.ModuleType)
                                                              or n == "models")}
    assert public == set(hj.__all__)
    assert "annotations" not in public and "PackageNotFoundError" not in public
    assert {"OUTPUTS", "EVIDENCE_OUTPUTS", "Model", "models", "find_cycle"} <= public


def test_a_sweep_without_a_progress_bar_prints_a_few_summary_lines(tmp_path, capfd):
    spec = hj.SweepSpec("quiet", model="helijax.models:duffing", axes=(hj.Axis.linspace("x", -2.0, 2.0, 16),),
                        k=2, dt=0.01, t_transient=1.0, t_measure=2.0, t_renorm=0.1, n_blocks=2, tile_size=1,
                        outputs=hj.OUTPUTS)
    hj.run_sweep(spec, str(tmp_path / "q.h5"), progress=False)
    lines = [x for x in capfd.readouterr().err.splitlines() if x.startswith("quiet:")]
    # 16 tiles: a line at each quarter of the points, the last at 100 %; not one per tile.
    assert len(lines) == 4 and lines[-1].startswith("quiet: 16/16 points (100 %") and "about" in lines[0]
    hj.run_sweep(spec, str(tmp_path / "t.h5"), progress=False, log="tiles")
    assert sum("tile" in x and "done" in x for x in capfd.readouterr().err.splitlines()) == 16
    with pytest.raises(hj.SweepError, match="log must be one of"):
        hj.run_sweep(spec, str(tmp_path / "u.h5"), progress=False, log="verbose")


def test_small_xla_programs_reach_the_persistent_cache(tmp_path):
    """A fresh process under HELIJAX_JAX_CACHE stores a program that compiles in milliseconds, and a second
    process loads it (it stores nothing new). JAX's default threshold (1 s) stored none of the sweeps' 0.01-0.6 s
    programs (the outputs', the Floquet search's, the regime rules' op-by-op compiles: 353 in a warm full
    fig6c_fractions, 9 s), so every process compiled them again."""
    import os
    import subprocess
    import sys

    cache = tmp_path / "jax"
    code = ("import helijax, jax, jax.numpy as jnp\n"
            "print(float(jax.jit(lambda x: jnp.sin(x) * 3.0 + x)(jnp.arange(7.0)).sum()))\n")
    env = {**os.environ, "HELIJAX_JAX_CACHE": str(cache)}
    stored = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        stored.append(sorted(p.name for p in cache.rglob("*-cache") if p.is_file()))
    assert stored[0], f"nothing stored under {cache}"
    assert stored[1] == stored[0]
