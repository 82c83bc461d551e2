"""Ensembles of initial states (issue 10): the states, the member dimension, fractions, resume."""

import dataclasses
import os

import numpy as np
import pytest
import xarray as xr

import helijax as hj
from helijax import _sweep
from helijax._sweep.ensemble import _unit_samples

# Table 1, where E1 (a sink) coexists with the hidden chaotic attractor (Fig. 4): a box of initial
# rates over the Fig. 4a window lands in several regimes even with short runs.
BOX = dict(lo=[-100.0, -100.0], hi=[100.0, 100.0], components=["omega_x", "omega_y"])
SHORT = dict(k=2, t_transient=20.0, t_measure=20.0, n_blocks=4, backend="native")


def spec(ensemble, **kw):
    return hj.SweepSpec("ens", (hj.Axis.of("I_z", [0.2410, 0.2416]),), **{**SHORT, "ensemble": ensemble, **kw})


def test_states_cube_and_box():
    e = hj.Ensemble(64, around=[1.0, 2.0, 3.0, 0.1, 0.2], scale=1e-3, seed=3, components=["omega_x", "a"])
    y = e.states(np.zeros(5))
    assert y.shape == (64, 5)
    np.testing.assert_array_equal(y[:, [1, 2, 4]], np.tile([2.0, 3.0, 0.2], (64, 1)))  # not varied
    assert np.all(np.abs(y[:, [0, 3]] - [1.0, 0.1]) <= 1e-3)
    assert np.all(y == e.states(np.zeros(5)))                      # a pure function of the seed
    assert not np.any(y[:, [0, 3]] == hj.Ensemble(64, around=e.around, scale=1e-3, seed=4, components=["omega_x", "a"])
                      .states(np.zeros(5))[:, [0, 3]])
    # around=None: the base state is the centre; components=None: all five.
    base = np.array([5.0, -5.0, 0.0, 0.0, 0.0])
    z = hj.Ensemble(16, scale=0.5).states(base)
    assert np.all(np.abs(z - base) <= 0.5) and np.all(np.std(z, axis=0) > 0.05)
    # Scrambled Sobol' with n = 2**m is a (0, m, d)-net: each of the n equal bins of every
    # coordinate holds exactly one point.
    b = hj.Ensemble.box([-1.0] * 5, [3.0] * 5, 16, sampler="sobol", seed=0).states(np.zeros(5))
    for j in range(5):
        assert sorted(np.floor((b[:, j] + 1.0) / 4.0 * 16).astype(int)) == list(range(16))
    h = hj.Ensemble.box([0.0], [1.0], 9, sampler="halton", seed=1, components=["b"]).states(np.zeros(5))
    assert np.all((h[:, 4] >= 0) & (h[:, 4] < 1)) and len(np.unique(h[:, 4])) == 9
    # The raw PCG64 doubles are multiples of 2**-53 in [0, 1): exact, no platform rounding.
    u = _unit_samples(1000, 3, "random", 7)
    assert np.all((u >= 0) & (u < 1)) and np.all(u * 2.0**53 == np.floor(u * 2.0**53))
    assert abs(u.mean() - 0.5) < 0.03


@pytest.mark.parametrize("make, match", [
    (lambda: hj.Ensemble(0), "n must be an integer >= 1, got 0"),
    (lambda: hj.Ensemble(4, scale=-1e-3), "scale must be >= 0, got -0.001"),
    (lambda: hj.Ensemble.box([0.0, 1.0], [1.0, 1.0], 4, components=["a", "b"]), "lo >= hi for b"),
    (lambda: hj.Ensemble.box([0.0], [1.0], 4, sampler="sobl", components=["a"]), "unknown ensemble sampler 'sobl'"),
    # A component is checked against the sweep's model, when the ensemble joins the spec.
    (lambda: hj.SweepSpec("x", (hj.Axis.linspace("I_y", 0.2, 0.3, 3),), ensemble=hj.Ensemble(4, components=["omega_q"])),
     "unknown ensemble component 'omega_q'"),
    (lambda: hj.SweepSpec("x", (hj.Axis.linspace("I_y", 0.2, 0.3, 3),), ensemble=hj.Ensemble(4, components=[7])),
     "ensemble component index 7 is out of range 0..4"),
    (lambda: hj.SweepSpec("x", (hj.Axis.linspace("omega_x", -1, 1, 3),),
                          ensemble=hj.Ensemble(4, components=["omega_x"])), "varies 'omega_x', which is also a sweep axis"),
    (lambda: hj.SweepSpec("x", (hj.Axis.linspace("omega_x", -1, 1, 3),),
                          ensemble=hj.Ensemble.box([0.0] * 5, [1.0] * 5, 4)), "varies 'omega_x', which is also"),
])
def test_bad_input_is_one_line_before_compute(make, match):
    with pytest.raises(hj.SweepError, match=match) as info:
        make()
    assert "\n" not in str(info.value)


def test_free_components_around_state_axes():
    s = hj.SweepSpec("x", (hj.Axis.linspace("omega_x", -1, 1, 3),), ensemble=hj.Ensemble(4, scale=1e-2))
    y0, _ = s.point_inputs(np.arange(s.n_lanes))
    np.testing.assert_array_equal(y0[:, 0], np.repeat([-1.0, 0.0, 1.0], 4))  # the axis sets omega_x
    np.testing.assert_array_equal(y0[:4, 1:], y0[4:8, 1:])                   # same offsets at every point
    assert np.all(np.abs(y0[:, 1:]) <= 1e-2) and len(np.unique(y0[:, 1])) == 4


def _bitwise(a, b, skip=()):
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        if v in skip:
            continue
        x, y = a[v].values, b[v].values
        assert x.dtype == y.dtype and x.shape == y.shape, v
        assert x.tobytes() == y.tobytes(), f"{v} differs in its bits"


# Tier 2, both backends: 13 s native, 40 s for the XLA twin's own programs; tier 1 covers a lane's independence of
# its batch in tests/test_native.py (test_lane_result_does_not_depend_on_batch_or_threads).
@pytest.mark.slow
@pytest.mark.parametrize("backend, sizes", [("native", (5, 16)), ("xla", (4, 8))])
def test_member_results_do_not_depend_on_the_tile_size(tmp_path, backend, sizes):
    ens = hj.Ensemble.box(**BOX, n=8, seed=0)
    kw = dict(backend=backend, t_transient=2.0, t_measure=4.0) if backend == "xla" else {}
    paths = []
    for ts in sizes:
        p = str(tmp_path / f"t{ts}.h5")
        hj.run_sweep(spec(ens, tile_size=ts, **kw), p, progress=False)
        paths.append(p)
    a, b = hj.load(paths[0]), hj.load(paths[1])
    _bitwise(a, b, skip=("tile_done",))
    assert a.regime.dims == ("I_z", "member") and a.lyapunov.dims == ("I_z", "member", "exponent")
    np.testing.assert_array_equal(a.member.values, np.arange(8))
    np.testing.assert_array_equal(a.initial_state.values[0], ens.states(np.zeros(5)))
    np.testing.assert_array_equal(a.initial_state.values[1], ens.states(np.zeros(5)))
    assert a.initial_state.attrs["units"] == "rad/s or rad"
    # A member equals the core engine run from its state, as a one-point sweep.
    s = spec(ens, tile_size=sizes[0], **kw)
    params, y0 = s.point((1, 6))
    np.testing.assert_array_equal(y0, ens.states(np.zeros(5))[6])
    r = hj.lyapunov_batch(hj.vector_field, y0[None], params, k=s.k, spec=s.benettin(), backend=backend,
                          early_exit=hj.EarlyExit() if s.early_exit else None)
    stored = a.lyapunov.values[1, 6]
    if backend == "native":  # a lane's arithmetic does not depend on its neighbours: the same bits
        np.testing.assert_array_equal(np.asarray(r.exponents)[0], stored)
    else:  # XLA vectorises a batch of one differently: the same to rounding
        np.testing.assert_allclose(np.asarray(r.exponents)[0], stored, rtol=1e-9, atol=1e-12)


def test_fractions_stored_readable_and_two_seeds_agree(tmp_path):
    out = {}
    for seed in (0, 1):
        p = str(tmp_path / f"s{seed}.h5")
        hj.run_sweep(spec(hj.Ensemble.box(**BOX, n=48, seed=seed)), p, progress=False)
        out[seed] = hj.load(p)
    ds = out[0]
    names = [r.name.lower() for r in hj.Regime]
    assert list(ds.regime_class.values) == names
    assert ds.regime_fraction.dims == ("I_z", "regime_class")
    # Where each member ends (settled_regime), over the members that did not diverge: the report's rule.
    end, ok = ds.settled_regime.values, ds.settled_regime.values != hj.Regime.DIVERGED
    counts = np.stack([np.sum(ok & (end == c), axis=-1) for c in range(len(names))], -1)
    np.testing.assert_array_equal(ds.regime_members.values + ds.diverged_members.values, 48)
    np.testing.assert_array_equal(ds.regime_fraction.values, counts / ds.regime_members.values[:, None])
    np.testing.assert_allclose(ds.regime_fraction.sum("regime_class").values, 1.0)
    assert np.all(ds.regime_fraction_low <= ds.regime_fraction) and np.all(ds.regime_fraction <= ds.regime_fraction_high)
    assert (ds.regime_fraction.values > 0).sum(axis=-1).min() >= 2  # bistable: not all one regime
    # Independent draws of the same basin shares: every pair of 95 % intervals overlaps.
    a, b = out
    lo = np.maximum(out[a].regime_fraction_low.values, out[b].regime_fraction_low.values)
    hi = np.minimum(out[a].regime_fraction_high.values, out[b].regime_fraction_high.values)
    assert np.all(lo <= hi)
    assert not np.array_equal(out[a].regime.values, out[b].regime.values)
    plain = xr.open_dataset(str(tmp_path / "s0.h5"), engine="h5netcdf")
    assert plain.regime_fraction.dims == ("I_z", "regime_class") and plain.attrs["complete"] == 1
    plain.close()


# Tier 2: 16 s; tier 1 covers resuming in tests/test_crash.py and the journal in test_kill_inside_the_derived_write_is_recovered_from_the_journal.
@pytest.mark.slow
def test_interrupted_ensemble_sweep_resumes_to_identical_data(tmp_path, monkeypatch):
    s = spec(hj.Ensemble.box(**BOX, n=8, seed=2), tile_size=3)
    full = str(tmp_path / "full.h5")
    hj.run_sweep(s, full, progress=False)

    def crashing(runner, todo):
        for i, (tile, flat) in enumerate(todo):
            if i == 2:
                raise KeyboardInterrupt
            yield tile, runner(flat)

    part = str(tmp_path / "part.h5")
    with pytest.raises(KeyboardInterrupt):
        hj.run_sweep(s, part, progress=False, executor=crashing)
    assert "regime_fraction" not in hj.load(part)
    # A crash while the whole-sweep datasets are computed keeps every tile; --resume redoes them.
    real = _sweep.run.ensemble_outputs
    monkeypatch.setattr(_sweep.run, "ensemble_outputs", lambda *a: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        hj.run_sweep(s, part, resume=True, progress=False)
    assert os.path.isdir(part + ".journal")
    mid = hj.load(part)  # every tile there, the fractions not yet: a reader keeps the journal
    assert "regime_fraction" not in mid and mid.tile_done.values.all() and os.path.isdir(part + ".journal")
    monkeypatch.setattr(_sweep.run, "ensemble_outputs", real)
    summary = hj.run_sweep(s, part, resume=True, progress=False)
    assert summary["complete"] and summary["points"] == 0
    a, b = hj.load(full), hj.load(part)
    _bitwise(a, b)
    assert int(b.attrs["complete"]) == 1 and not os.path.isdir(part + ".journal")
    # Resuming a finished file recomputes the derived datasets in place, once.
    hj.run_sweep(s, part, resume=True, progress=False)
    _bitwise(a, hj.load(part))


def test_kill_inside_the_derived_write_is_recovered_from_the_journal(tmp_path, monkeypatch):
    """The whole-sweep datasets reach the journal whole before the file is touched: a crash
    half-way through writing them into the file leaves the dirty marker, and the next open
    rebuilds the file from the skeleton, the tile records and the derived record."""
    from helijax import _store

    s = spec(hj.Ensemble.box(**BOX, n=6, seed=4), tile_size=4)
    full, part = str(tmp_path / "full.h5"), str(tmp_path / "part.h5")
    hj.run_sweep(s, full, progress=False)
    real = _store.journal._write_derived

    def torn(f, derived, digest):
        f.create_dataset("regime_fraction", data=np.zeros(3))  # a half-written file
        raise KeyboardInterrupt

    monkeypatch.setattr(_store.journal, "_write_derived", torn)
    with pytest.raises(KeyboardInterrupt):
        hj.run_sweep(s, part, progress=False)
    monkeypatch.setattr(_store.journal, "_write_derived", real)
    assert os.path.exists(os.path.join(part + ".journal", "dirty"))
    _bitwise(hj.load(full), hj.load(part))  # rebuilt on load, nothing recomputed
    assert not os.path.isdir(part + ".journal")


def test_attractors_command_recomputes_a_finished_file(tmp_path, capsys):
    from helijax.cli import main

    s = spec(hj.Ensemble.box(**BOX, n=6, seed=4), tile_size=4)
    a = str(tmp_path / "a.h5")
    hj.run_sweep(s, a, progress=False)
    ref = hj.load(a)
    assert ref.attractor.dims == ("I_z", "member") and ref.attractor_fraction.dims == ("I_z", "attractor_id")
    assert np.all(ref.attractor.values >= 0)  # every member has an id (short runs: none diverge)
    np.testing.assert_allclose(ref.attractor_fraction.sum("attractor_id").values, 1.0)
    assert main(["attractors", a]) == 0 and "regime_fraction" in capsys.readouterr().out
    _bitwise(ref, hj.load(a))
    plain = str(tmp_path / "plain.h5")
    hj.run_sweep(hj.SweepSpec("p", (hj.Axis.of("I_z", [0.2410]),), **SHORT), plain, progress=False)
    assert main(["attractors", plain]) == 2
    assert "not an ensemble sweep" in capsys.readouterr().err


def test_member_outcomes_one_rule_for_file_report_and_plots():
    from helijax._analysis.regimes import member_outcomes

    R = hj.Regime
    regime = np.array([R.TRANSIENT, R.CHAOTIC, R.DIVERGED, -1, R.UNDETERMINED], np.int8)
    settled = np.array([R.PERIODIC, R.CHAOTIC, R.DIVERGED, -1, R.UNDETERMINED], np.int8)
    codes, counted = member_outcomes(regime, settled)
    assert codes.tolist() == [R.PERIODIC, R.CHAOTIC, R.DIVERGED, -1, R.UNDETERMINED]
    assert counted.tolist() == [True, True, False, False, True]
    codes, counted = member_outcomes(np.array([np.nan, float(R.SINK)]))  # a float file: NaN = not computed
    assert codes.tolist() == [-1, R.SINK] and counted.tolist() == [False, True]


def test_one_orbit_basin_map_stores_its_basin_entropy(tmp_path):
    # Issue 10: a map over two state axes (Fig. 4a) ends with S_b and S_bb (Daza et al. 2016) in the file,
    # from the outcome of each start (equilibrium reached, else regime), the tested basin_entropy's input.
    from helijax._analysis.basins import basin_entropy, orbit_outcomes
    from helijax.sweeps import fig4_basin

    spec = dataclasses.replace(fig4_basin.build(10), dt=2e-3, t_transient=20.0, t_measure=20.0, tile_size=32)
    p = str(tmp_path / "b.h5")
    hj.run_sweep(spec, p, progress=False)
    ds = hj.load(p)
    assert ds.attrs["complete"] == 1 and ds.basin_entropy.dims == ()
    lab = orbit_outcomes(ds.regime.values, ds.equilibrium.values)
    assert len(np.unique(lab)) >= 2  # E1 and something else: a boundary to measure
    Sb, Sbb, _, Nb = basin_entropy(lab, 5)
    assert float(ds.basin_entropy) == Sb and float(ds.boundary_basin_entropy) == Sbb and int(ds.basin_boundary_boxes) == Nb
    assert ds.basin_entropy.attrs["box_cells"] == 5 and 0 < Sb <= Sbb <= np.log(len(np.unique(lab)))
