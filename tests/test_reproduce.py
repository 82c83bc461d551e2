"""The paper reproduction: every sweep script on a tiny grid, report rows from computed values,
the report end to end (smoke mode), and `helijax plot`."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import helijax as hj
from helijax import _paper as paper
from helijax import _report as rep
from helijax._sweep.scripts import load_sweep_script

SWEEPS = sorted((Path(__file__).resolve().parent.parent / "sweeps").glob("fig*.py"))
#: Scripts whose tiny run costs 6-23 s of compiles (trajectory solvers, the control field): tier 2, where the
#: smoke reproduction of tests/test_wheel.py runs them again; the other scripts stay in tier 1.
SLOW_SCRIPTS = {"fig3_modes", "fig4_basin", "fig6a_Iz", "fig7_control", "fig7_control_probability", "fig6a_fractions",
                "fig6d_points", "fig7_switch_on"}


def test_every_figure_has_a_script():
    names = {p.stem for p in SWEEPS}
    assert {s[:-3] for s, _ in rep.JOBS} == names
    for fig in ("fig3", "fig4", "fig5", "fig6a", "fig6b", "fig6c", "fig6d", "fig7"):
        assert any(n.startswith(fig) for n in names), fig


@pytest.mark.parametrize("script", [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_SCRIPTS else p
                                    for p in SWEEPS], ids=lambda p: p.stem)
def test_sweep_script_on_a_tiny_grid(script, tmp_path):
    build = load_sweep_script(str(script))
    full = build(None)
    spec = rep.shorten(build(rep.SMOKE_RESOLUTION.get(script.name, 201)))
    out = str(tmp_path / f"{script.stem}.h5")
    summary = hj.run_spec(spec, out, progress=False, config_text=script.read_text())
    assert summary["complete"]
    ds = hj.load(out)
    assert ds.attrs["config_text"] == script.read_text()
    if isinstance(spec, hj.SweepSpec):
        members = ("member",) if spec.ensemble is not None else ()
        assert tuple(ds.regime.dims) == tuple(a.name for a in spec.axes) + members
        assert np.all(ds.regime.values >= 0) and np.all(ds.tile_done.values == 1)
        assert ds.lyapunov.shape[-1] == spec.k
        # The script's real settings: long enough for the ~165 s spin-up phase.
        assert full.t_transient >= 200.0 and full.t_measure >= 200.0
        if script.stem.endswith(("_fractions", "_probability")):  # issue 10: ensembles near the origin
            assert full.ensemble.n >= (32 if script.stem in ("fig6a_fractions", "fig6b_fractions") else 8)
            states = full.member_states()
            assert np.max(np.abs(states)) <= 1e-3 and np.unique(states, axis=0).shape[0] == full.ensemble.n
            assert ds.regime_fraction.dims == (*(a.name for a in spec.axes), "regime_class")
    else:
        assert list(ds.run.values) == [r.name for r in spec.runs]
        assert ds.trajectory.shape == (len(spec.runs), spec.n_save, 8)
        assert np.all(np.isfinite(ds.lyapunov.values))


def test_equilibrium_rows_are_computed_not_copied():
    p = hj.HeliParams()
    rows, E1 = rep.equilibrium_rows(p, "E1", paper.E1, paper.E1_DECIMALS, paper.E1_EIGENVALUES, n_starts=1024)
    state, eigs, stab = rows
    assert state.verdict == "differs" and "omega_z -29.54568" in state.reason
    assert "not an equilibrium to its digits" in state.reason
    assert eigs.verdict == "differs" and "eigenvalues at the printed (inexact) state" in eigs.reason
    assert stab.helijax == "stable-focus" and stab.verdict == "agrees"
    # Change a parameter: the computed row changes with it.
    rows2, E1b = rep.equilibrium_rows(p.replace(tau=0.11), "E1", paper.E1, paper.E1_DECIMALS, paper.E1_EIGENVALUES,
                                      n_starts=1024)
    assert rows2[0].helijax != state.helijax and rows2[1].helijax != eigs.helijax
    assert np.linalg.norm(E1 - E1b) > 1e-3
    rows3, _ = rep.equilibrium_rows(p, "E2", paper.E2, paper.E2_DECIMALS, paper.E2_EIGENVALUES, n_starts=1024)
    assert "sign typo: +12.0954" in rows3[1].reason


def test_e3_sign_typo_is_reported():
    pc = hj.HeliParams(**paper.SEC34, k=18.0, beta=10.0)
    rows, E3 = rep.equilibrium_rows(pc, "E3", paper.E3, paper.E3_DECIMALS, t=float("inf"))
    assert "sign typo in a" in rows[0].reason
    assert E3[3] == pytest.approx(0.0308, abs=1e-4)


def test_lyapunov_and_interval_rules():
    sink = rep.lyapunov_value_row("x", -1.2304, -1.287, 0.012, "s", exact=-1.2940)
    assert sink.verdict == "differs" and "real parts of its eigenvalues" in sink.reason
    # An exact limit: the printed value may be off by its own rounding (-0.45 stands for [-0.455, -0.445]).
    assert rep.lyapunov_value_row("x", -0.45, -0.4469, 1e-14, "s", exact=-0.4469).verdict == "agrees"
    assert rep.lyapunov_value_row("x", -0.44, -0.4469, 1e-14, "s", exact=-0.4469).verdict == "differs"
    assert rep.lyapunov_value_row("x", 1.10866, 1.05, 0.11, "s").verdict == "agrees"
    assert rep.lyapunov_value_row("x", 3.992, 0.45, 0.02, "s").verdict == "differs"
    x = np.linspace(0.20, 0.26, 13)
    reg = np.where((x >= 0.23) & (x <= 0.245), hj.Regime.CHAOTIC, hj.Regime.SINK).astype(np.int8)
    ok = rep.interval_row("c", (0.231, 0.245), x, reg, {"chaotic"}, "s")
    assert ok.verdict == "agrees"
    bad = rep.interval_row("c", (0.231, 0.255), x, reg, {"chaotic"}, "s")
    assert bad.verdict == "differs"
    div = np.where(x < 0.22, hj.Regime.DIVERGED, reg).astype(np.int8)
    assert rep.interval_row("c", (0.20, 0.21), x, div, {"chaotic"}, "s").verdict == "unresolved"
    unb = np.where(reg == hj.Regime.SINK, hj.Regime.UNBOUNDED, reg).astype(np.int8)
    st = rep.stable_claim_row("s", x, unb, np.full(x.shape, 0.8), [(0.231, 0.245)], "s")
    assert st.verdict == "differs" and "grows linearly" in st.reason and "0.80 rad/s^2" in st.helijax
    iv = rep.regime_intervals(x, reg)
    assert [r for r, *_ in iv] == ["sink", "chaotic", "sink"]


def test_onset_time_from_the_orbit_itself():
    t = np.linspace(0, 300, 30001)
    quiet = 0.5 + 0.01 * np.sin(t)
    w = np.where(t < 170.0, quiet, 40.0 * (1 + np.sin(7 * t) ** 2))
    t_on, lo, hi = rep.onset_time(t, w, 0 * w)
    assert 169.9 < t_on < 170.1 and lo <= t_on <= hi


# The smoke reproduction end to end (the report's rows and figures, and --reuse rewriting it from the
# kept files) runs once, from an installed wheel: tests/test_wheel.py.


# Tier 2: a second interpreter with its imports and compiles (about 15 s).
@pytest.mark.slow
def test_the_second_process_writes_the_files_this_one_would(tmp_path):
    """The jobs beside the sweeps (``_Side``): the same data as the same specs run here, the labels exactly and
    the numbers to 1e-12 relative; their seconds entered in the context; a job's error raised here, naming its
    cause.

    Not bit for bit: run in the tier-2 process after other tests, this process's exponents differed in the last
    bit (4e-16) from the fresh second process's, the open finding that in-process numerics depend on what ran
    before in the process (the Dask and explorer tests run in processes of their own for it)."""
    import dataclasses

    import h5py

    from helijax._report.jobs import Context
    from helijax._report.reproduce import _Side, _run_jobs

    specs = rep.build_specs("smoke", scripts=["fig4b_trajectories.py", "fig5_onset.py"])
    ctx = Context("smoke", tmp_path, tmp_path / "side", tmp_path / "figs", False)
    ctx.data.mkdir()
    side = _Side(ctx, specs, reuse=False, cycles=False)
    try:
        got = side.paths()
    finally:
        side.close()
    here = dataclasses.replace(ctx, data=tmp_path / "here", timings={}, cpu={})
    here.data.mkdir()
    want = _run_jobs(here, specs)
    assert sorted(got) == sorted(want) == ["fig4b_trajectories", "fig5_onset"]
    for stem in got:
        assert ctx.timings[stem] > 0 and ctx.cpu[stem] > 0
        a, b = hj.load(got[stem]), hj.load(want[stem])
        np.testing.assert_array_equal(a["regime"].values, b["regime"].values, err_msg=f"{stem}: regime")
        for name in ("trajectory", "lyapunov"):
            np.testing.assert_allclose(a[name].values, b[name].values, rtol=1e-12, atol=1e-14,
                                       err_msg=f"{stem}: {name}")
    # A job that fails in the second process fails the run here, with its own message.
    bad = tmp_path / "ro"
    bad.mkdir()
    with h5py.File(bad / "fig5_onset.h5", "w") as h:  # not a helijax file: refused on resume
        h.attrs["x"] = 1
    side = _Side(dataclasses.replace(ctx, data=bad, mode="full"), {"fig5_onset.py": specs["fig5_onset.py"]},
                 reuse=False, cycles=False)
    try:
        with pytest.raises(hj.HelijaxError) as e:
            side.paths()
        assert "fig5_onset.h5" in str(e.value) and "\n" not in str(e.value)
    finally:
        side.close()


# Tier 2: a subprocess run of `helijax plot` (12 s); tier 1 covers plot_file in tests/test_plot.py.
@pytest.mark.slow
def test_plot_cli_writes_the_figures(tmp_path):
    spec = hj.SweepSpec("p", axes=(hj.Axis.linspace("I_y", 0.2, 0.4, 3), hj.Axis.linspace("I_z", 0.2, 0.4, 3)),
                        params={"I_x": 0.29}, k=2, t_transient=2.0, t_measure=4.0)
    path = str(tmp_path / "p.h5")
    hj.run_sweep(spec, path, progress=False)
    r = subprocess.run([sys.executable, "-m", "helijax.cli", "plot", path, "--out", str(tmp_path / "figs")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    written = r.stdout.split()
    assert {Path(w).name for w in written} == {"p_lyapunov_map.png", "p_regime_map.png"}
    assert all(Path(w).stat().st_size > 10_000 for w in written)
    bad = subprocess.run([sys.executable, "-m", "helijax.cli", "plot", str(tmp_path / "none.h5")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "no such file" in bad.stderr


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


# Tier 2: a smoke reproduction started and killed (about 10 s).
@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_killing_the_run_ends_its_second_process(tmp_path):
    """SIGKILL to ``helijax reproduce`` runs none of its clean-up: the second process, busy with its jobs, must
    still end (it watches its parent) instead of computing on for minutes."""
    import time

    proc = subprocess.Popen([sys.executable, "-m", "helijax.cli", "reproduce", "--smoke", "--no-progress", "--out",
                             str(tmp_path / "r")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline, kids = time.time() + 120, []
        while time.time() < deadline and not kids:
            kids = [k for k in _children(proc.pid) if "spawn_main" in Path(f"/proc/{k}/cmdline").read_text()]
            time.sleep(0.1)
        assert kids, "no second process started"
        time.sleep(1.0)  # it is importing helijax or running its first job
        assert all(_alive(k) for k in kids)
    finally:
        proc.kill()
        proc.wait()
    deadline = time.time() + 6  # its smoke jobs alone would take it longer
    while time.time() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    assert not any(_alive(k) for k in kids), "the second process outlived the run"


def test_fig6a_fractions_is_the_issues_sweep():
    spec = load_sweep_script(str(SWEEPS[0].parent / "fig6a_fractions.py"))(7)
    (axis,) = spec.axes
    assert axis.name == "I_z" and len(axis.values) == 7 and (axis.values[0], axis.values[-1]) == (0.22, 0.25)
    assert spec.params["I_x"] == 0.29 and spec.params["I_y"] == 0.233 and spec.ensemble.n >= 32
    assert spec.ensemble.scale == 1e-3 and not any(spec.y0)


def test_reproduce_refuses_an_unknown_backend_before_computing(tmp_path):
    with pytest.raises(hj.SweepError, match="backend must be one of"):
        rep.reproduce("smoke", str(tmp_path / "r"), backend="gpu")
    assert not (tmp_path / "r").exists()
    r = subprocess.run([sys.executable, "-m", "helijax.cli", "reproduce", "--quick", "--backend", "tpu", "--out",
                        str(tmp_path / "r")], capture_output=True, text=True)
    assert r.returncode == 2 and "invalid choice: 'tpu'" in r.stderr


def test_onset_ensemble_row_reads_about_as_five_seconds_around_the_members():
    on = np.r_[166.4 + 2.8 * np.linspace(0, 1, 30), np.nan, np.nan]
    row = rep.onset_ensemble_row(165.0, on, "s")
    assert row.verdict == "agrees" and "30 of 32 members rise" in row.helijax
    assert rep.onset_ensemble_row(150.0, on, "s").verdict == "differs"   # 16 s before every member
    assert rep.onset_ensemble_row(174.0, on, "s").verdict == "agrees"    # within 5 s of the 97.5th percentile
    assert rep.onset_ensemble_row(174.5, on, "s").verdict == "differs"   # 169.13 + 5 < 174.5
    assert rep.onset_ensemble_row(165.0, np.array([np.nan, 170.0]), "s").verdict == "unresolved"


def test_onset_ensemble_members_rise_together():
    # Sect. 3.4 from near the origin: the slow yaw spin-up sets the onset, so the members rise within a few s
    # of the one orbit from the origin (167.7 s with this detector; the paper says about 165 s).
    on, settings = rep.onset_ensemble(hj.HeliParams(**paper.SEC34), 3)
    assert np.all(np.isfinite(on)) and np.all((160.0 < on) & (on < 175.0)) and "Dopri8" in settings


def test_an_adaptive_map_cannot_agree_on_a_share_that_counts_specks():
    """Issue 27: the border rows that count every border cell, specks included, are 'unresolved' where they would
    agree on an adaptive map (its missed specks are absent), keep 'differs' with the note, and are untouched on
    a brute-force map; other rows are never touched."""
    import xarray as xr

    from helijax._report.bifurcation import SPECK_COUNTING, adaptive_border_rows

    rows = [rep.Row(SPECK_COUNTING[0], "p", "93.5% of 597 border cells", "s", "agrees", "558 of 567 within"),
            rep.Row(SPECK_COUNTING[1] + " of the slow cycles (I_x = 0.29)", "p", "x", "s", "differs", "far"),
            rep.Row("Fig. 6c: what bounds the stable-hover (sink) region", "p", "x", "s", "agrees", "")]
    computed = np.zeros((4, 4), bool)
    computed[::2, ::2] = True
    mp = xr.Dataset({"computed": (("I_y", "I_z"), computed)},
                    attrs={"adaptive_guard_mismatches": 2, "adaptive_guard_points": 713})
    got = adaptive_border_rows(rows, mp)
    assert [r.verdict for r in got] == ["unresolved", "differs", "agrees"]
    assert "adaptive map (4 of 16 points computed" in got[0].reason and "558 of 567 within" in got[0].reason
    assert "2 mismatches in 713" in got[1].reason and got[1].reason.startswith("far; ")
    assert got[2] == rows[2]
    brute = xr.Dataset({"computed": (("I_y", "I_z"), np.ones((4, 4), bool))})
    assert adaptive_border_rows(rows, brute) == rows and adaptive_border_rows(rows, xr.Dataset()) == rows
