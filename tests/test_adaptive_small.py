"""Adaptive sweeps on the helicopter itself, small enough for tier 1 (issue 27): a refined Fig. 6c-style
map against brute force, and ``helijax status`` while its rounds run; the sequential Fig. 6c ensemble's
report rows (each claim judged by a rule exact for the design); the reproduction's time estimate."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

import helijax as hj
from helijax._paper import FIG6_IX
from helijax._sweep.tiles import TileRunner
from helijax._store.reader import format_status, sweep_status


def tiny_map(**kw):
    # 40 s orbits from the origin over the whole Fig. 6c square: the sink wedge, the spin-up and a few
    # periodic/chaotic cells already separate (13 x 13, coarse step 4: three refinement levels).
    return hj.SweepSpec("tiny", axes=(hj.Axis.linspace("I_y", 0.01, 1.0, 13), hj.Axis.linspace("I_z", 0.01, 1.0, 13)),
                        params={"I_x": FIG6_IX}, y0=(0.0,) * 5, k=2, dt=2e-3, t_transient=20.0, t_measure=20.0, **kw)


def test_tiny_helicopter_map_adaptive_equals_brute_force_and_status_shows_its_round(tmp_path):
    brute, adapt = str(tmp_path / "brute.h5"), str(tmp_path / "adaptive.h5")
    hj.run_sweep(tiny_map(), brute, progress=False)
    seen = []

    def watching(runner, jobs):  # the in-process executor, reading the file's status between chunks
        for key, flat in jobs:
            seen.append(format_status(sweep_status(adapt)))
            yield key, runner(flat)

    spec = tiny_map(adaptive=hj.Refinement(coarse=4, guard=0.1))
    hj.run_sweep(spec, adapt, progress=False, executor=watching)
    b, a = hj.load(brute), hj.load(adapt)
    comp = a.computed.values > 0
    assert 0 < comp.sum() < comp.size  # it saved work
    labels = np.unique(b.regime.values)
    assert len(labels) >= 3  # the brute-force map has borders to find
    # Computed points are the brute force's own runs, bit for bit; inherited ones got the right label.
    np.testing.assert_array_equal(a.lyapunov.values[comp], b.lyapunov.values[comp])
    np.testing.assert_array_equal(a.regime.values, b.regime.values)
    # And a computed point is what one lane computes on its own.
    flat = np.flatnonzero(comp.ravel())[:5]
    np.testing.assert_array_equal(TileRunner(tiny_map())(flat)["regime"], a.regime.values.ravel()[flat])
    # helijax status, during the rounds: which round, its progress, the share computed so far.
    assert seen[0].splitlines()[2].startswith("adaptive: refinement round 0 (the coarse grid, every 4-th point): 0/")
    later = [s for s in seen if "refinement round 2 (level 2 of" in s]
    assert later and "grid points computed so far" in later[0] and "/169" in later[0]
    assert "adaptive:" not in format_status(sweep_status(adapt))  # finished: the ordinary lines


def test_sequential_row_helpers_pick_the_design_each_claim_needs():
    from helijax._analysis.regimes import Regime as R
    from helijax._report import fractions as FR

    seq = hj.Sequential(outcome="chaotic", first=2, step=1, full_at=[(0.5, 0.9)])
    codes, valid = np.arange(2 * 3 * 4).reshape(2, 3, 4), np.ones((2, 3, 4), bool)
    c1, v1 = FR.first_round(codes, valid, seq)
    assert c1.shape == (2, 3, 2) and np.array_equal(c1, codes[..., :2]) and v1.all()
    assert FR.first_round(codes, valid, None)[0] is codes  # a fixed ensemble: every member
    assert FR.is_sequential_claim(seq, [R.CHAOTIC]) and not FR.is_sequential_claim(seq, [R.SINK])
    assert not FR.is_sequential_claim(seq, [R.CHAOTIC], threshold=0.25) and not FR.is_sequential_claim(None, [R.CHAOTIC])
    coords = (np.array([0.0, 0.6]), np.array([0.0, 0.5, 1.0]))
    assert FR.is_fixed_cell(seq, coords, (0.45, 0.95)) and not FR.is_fixed_cell(seq, coords, (0.0, 0.95))
    assert seq.fixed_cells(coords).tolist() == [5] and not FR.is_fixed_cell(None, coords, (0.5, 0.9))
    assert "first round's 2 members per cell" in FR.first_round_note(seq) and FR.first_round_note(None) == ""


@pytest.mark.slow  # tier 2 (README): two small ensemble sweeps, their analyses compiled at several batch sizes
def test_sequential_ensemble_rows_judge_each_claim_by_a_rule_exact_for_its_design(tmp_path):
    from helijax import _paper as paper
    from helijax import _report as rep
    from helijax._report import fractions as FR
    from helijax._report.ensembles import map_fraction_rows

    # The four marked points of Fig. 6d on a 3 x 3 grid (d1 and d3 share their nearest cell), 4 members, a
    # first round of 2, d4's cell a fixed ensemble.
    ys, zs = [0.053, 0.239, 0.55], [0.1, 0.238, 0.5]
    spec = hj.SweepSpec("f", axes=(hj.Axis.of("I_y", ys), hj.Axis.of("I_z", zs)), params={"I_x": FIG6_IX},
                        y0=(0.0,) * 5, k=2, dt=2e-3, t_transient=10.0, t_measure=10.0,
                        ensemble=hj.Ensemble(n=4, scale=1e-3, seed=0),
                        adaptive=hj.Sequential(outcome="chaotic", first=2, step=1, full_at=[paper.FIG6D_POINTS["d4"]]))
    out = str(tmp_path / "seq.h5")
    hj.run_sweep(spec, out, progress=False)
    ds = hj.load(out)
    seq = FR.sequential_of(ds)
    bare = ds.copy()
    bare.attrs = {}
    assert seq == spec.adaptive and FR.sequential_of(bare) is None
    rows = map_fraction_rows(ds)
    region, cells = rows[0], rows[1:]
    # The pooled claim: only the first round (2 members at each of 9 cells), whatever ran later.
    assert re.search(r"M = 18\b", region.helijax) and "first round's 2 members per cell" in region.reason
    used = ds.members_used.values
    for (name, ((iy, iz), claim, _, _)), row in zip(paper.FIG6D.items(), cells):
        i, j = int(np.argmin(np.abs(np.array(ys) - iy))), int(np.argmin(np.abs(np.array(zs) - iz)))
        if (i, j) == (2, 2):  # d4, full_at: every member ran in the first round, a fixed design
            assert used[i, j] == 4 and re.search(r"M = 4\b", row.helijax) and "fixed ensemble" in row.reason
            assert int(ds.regime.isel(I_y=i, I_z=j).min()) >= 0  # no member left un-run
            continue
        if claim == "chaotic":  # the stopping rule's own claim: its stored verdict and its z
            code = int(ds.sequential_verdict.values[i, j])
            assert row.verdict == {1: "agrees", -1: "differs", 0: "mixed"}[code]
            assert "the sequential rule's verdict" in row.reason and "(sequential)" in row.helijax
        else:
            assert "first round's 2 members" in row.reason and re.search(r"M = 2\b", row.helijax)
    assert "sampled sequentially" in FR.ensemble_text(ds) and "members run" in FR.ensemble_text(ds)
    # A fixed ensemble's rows are unchanged: no note, every member.
    fixed = str(tmp_path / "fixed.h5")
    hj.run_sweep(dataclasses.replace(spec, adaptive=None), fixed, progress=False)
    frow = map_fraction_rows(hj.load(fixed))
    assert re.search(r"M = 36\b", frow[0].helijax) and "sequentially" not in frow[0].reason
    assert rep.Row is type(frow[0])


def test_the_time_estimate_is_its_model_on_the_measured_rate():
    from helijax._report import jobs as J
    from helijax.sweeps import fig6c_fractions, fig6c_inertia_map

    specs = {"fig6c_inertia_map.py": J.with_adaptive(fig6c_inertia_map.build(200), "fig6c_inertia_map.py", "full"),
             "fig6c_fractions.py": J.with_adaptive(fig6c_fractions.build(24), "fig6c_fractions.py", "full")}
    assert isinstance(specs["fig6c_inertia_map.py"].adaptive, hj.Refinement)
    assert isinstance(specs["fig6c_fractions.py"].adaptive, hj.Sequential)
    r = 3.0e7
    est = J.expected_seconds(specs, r, "full")
    # By hand: the reference runs' seconds (at their own point-steps, 200 x 200 points x 500k steps and
    # 24 x 24 cells x 16 members x 500k steps) x the adaptive shares, with the analysis, at the rate's ratio.
    (t_map, s_map), (t_ens, s_ens) = J.JOB_SECONDS["full"]["fig6c_inertia_map.py"], J.JOB_SECONDS["full"]["fig6c_fractions.py"]
    assert (s_map, s_ens) == (200 * 200 * 500_000, 24 * 24 * 16 * 500_000)
    a_map, a_ens = J.ADAPTIVE_WORK["full"]["fig6c_inertia_map.py"], J.ADAPTIVE_WORK["full"]["fig6c_fractions.py"]
    # Each part: its kernel share (KERNEL_SHARE) at the rates' ratio, the rest as on the reference machine.
    def here(ref_s, part, rate=r):
        k = J.KERNEL_SHARE["full"].get(part, J.DEFAULT_KERNEL_SHARE)
        return ref_s * (k * J.REFERENCE_RATE / rate + 1 - k)

    # The second process's work after its jobs (the cycles' curves, the analysis's inputs): the sweeps overlap it.
    def beside(rate=r):
        return here(J.CYCLE_SECONDS["full"], "cycles", rate) + here(J.INPUT_SECONDS["full"], "inputs", rate)

    by_hand = (J.SPEC_SECONDS["full"] + max(here(t_map * a_map, "fig6c_inertia_map.py")
                                            + here(t_ens * a_ens, "fig6c_fractions.py"), beside())
               + here(J.ANALYSIS_SECONDS["full"], "analysis"))
    assert est == pytest.approx(by_hand, rel=1e-12)
    # Twice the rate: the kernels' part halves, the rest stays. Without the adaptivity the map costs its reference.
    k_map = J.KERNEL_SHARE["full"].get("fig6c_inertia_map.py", J.DEFAULT_KERNEL_SHARE)
    assert 0 < k_map < 1
    assert J.expected_seconds(specs, 2 * r, "full") == pytest.approx(
        J.SPEC_SECONDS["full"] + max(here(t_map * a_map, "fig6c_inertia_map.py", 2 * r)
                                     + here(t_ens * a_ens, "fig6c_fractions.py", 2 * r), beside(2 * r))
        + here(J.ANALYSIS_SECONDS["full"], "analysis", 2 * r))
    assert J.expected_seconds(specs, 2 * r, "full") < est
    plain = {**specs, "fig6c_inertia_map.py": dataclasses.replace(specs["fig6c_inertia_map.py"], adaptive=None)}
    assert J.expected_seconds(plain, r, "full") - est == pytest.approx(
        here(t_map, "fig6c_inertia_map.py") + here(t_ens * a_ens, "fig6c_fractions.py")
        - max(here(t_map * a_map, "fig6c_inertia_map.py") + here(t_ens * a_ens, "fig6c_fractions.py"), beside()))
    # Half the resolution: a quarter of the point-steps, a quarter of the reference seconds.
    half = {"fig6c_inertia_map.py": fig6c_inertia_map.build(100)}
    assert J.expected_seconds(half, J.REFERENCE_RATE, "full") == pytest.approx(
        J.SPEC_SECONDS["full"] + max(t_map / 4, J.CYCLE_SECONDS["full"] + J.INPUT_SECONDS["full"])
        + J.ANALYSIS_SECONDS["full"])
    # A spec the tables do not know: the refinement's planned minimum, coarse grid (26 of 200 per axis) + guard.
    s = dataclasses.replace(specs["fig6c_inertia_map.py"], adaptive=hj.Refinement(coarse=8, guard=0.02))
    assert J.adaptive_share(s, "mine.py", "full") == pytest.approx((26 / 200) ** 2 + 0.02)
    assert J.adaptive_share(specs["fig6c_fractions.py"], "mine.py", "full") == pytest.approx(6 / 16)
    # The jobs beside the sweeps overlap them: the model adds the larger of the two processes, not the sum.
    side = {"fig3_modes.py": __import__("helijax.sweeps.fig3_modes", fromlist=["x"]).build(None)}
    steps = J.point_steps(side["fig3_modes.py"])
    alone = J.expected_seconds(side, J.REFERENCE_RATE, "full")
    assert alone == pytest.approx(J.SPEC_SECONDS["full"] + J.job_seconds("fig3_modes.py", steps, 1.0, "full")
                                  + J.CYCLE_SECONDS["full"] + J.INPUT_SECONDS["full"] + J.ANALYSIS_SECONDS["full"])
    both = J.expected_seconds({**specs, **side}, r, "full")
    assert both == pytest.approx(J.expected_seconds(specs, r, "full"))  # the sweeps are the longer
    with pytest.raises(hj.SweepError, match="needs a measured rate > 0") as e:
        J.expected_seconds(specs, 0.0, "full")
    assert "\n" not in str(e.value)
    line = __import__("helijax._report.reproduce", fromlist=["x"]).announcement("full", "o", 270.0, 4.1e7, 1.2)
    assert line.startswith("helijax reproduce --full: expected about 4.5 min") and "41 M point-steps/s" in line
    assert line.endswith("cold caches: compiles included)")
    warm = __import__("helijax._report.reproduce", fromlist=["x"]).announcement("quick", "o", 150.0, 4.1e7, 1.2, True)
    assert warm.endswith("warm caches)") and "expected about 2.5 min" in warm


def test_a_resumed_or_reused_run_announces_only_the_work_its_files_lack(tmp_path):
    import h5py

    from helijax._report import jobs as J
    from helijax.sweeps import fig6c_inertia_map

    spec = dataclasses.replace(tiny_map(), axes=(hj.Axis.linspace("I_y", 0.2, 0.3, 2),
                                                 hj.Axis.linspace("I_z", 0.2, 0.3, 2)))
    hj.run_sweep(spec, str(tmp_path / "fig6c_inertia_map.h5"), progress=False)
    with h5py.File(tmp_path / "fig3_modes.h5", "w") as fh:  # a trajectory job's file, written whole
        fh.attrs["end_time"] = "2026-12-21T10:00:00"
    (tmp_path / "fig6a_Iz.h5").write_bytes(b"not hdf5")  # unreadable: counts as not done
    left = J.work_left(tmp_path, ["fig6c_inertia_map.py", "fig3_modes.py", "fig6a_Iz.py", "fig4_basin.py"])
    assert left == {"fig6c_inertia_map.py": 0.0, "fig3_modes.py": 0.0}
    specs = {"fig6c_inertia_map.py": fig6c_inertia_map.build(200)}
    t_map = J.JOB_SECONDS["full"]["fig6c_inertia_map.py"][0]
    fixed = J.SPEC_SECONDS["full"] + J.ANALYSIS_SECONDS["full"]
    assert J.expected_seconds(specs, J.REFERENCE_RATE, "full") == pytest.approx(fixed + t_map)
    # Finished: only the cycles' curves and the analysis's inputs (recomputed every run) beside nothing, and the
    # analysis.
    after = J.CYCLE_SECONDS["full"] + J.INPUT_SECONDS["full"]
    assert J.expected_seconds(specs, J.REFERENCE_RATE, "full", left) == pytest.approx(fixed + after)
    half = J.expected_seconds(specs, J.REFERENCE_RATE, "full", {"fig6c_inertia_map.py": 0.5})
    assert half == pytest.approx(fixed + max(t_map / 2, after))


def test_the_reproduction_can_run_without_adaptivity(monkeypatch):
    from helijax._report import jobs as J
    from helijax.sweeps import fig6c_inertia_map

    spec = fig6c_inertia_map.build(200)
    assert J.with_adaptive(spec, "fig6c_inertia_map.py", "quick") is spec  # quick maps are too coarse to gain
    assert J.with_adaptive(spec, "fig6c_inertia_map.py", "full").adaptive == hj.Refinement(coarse=8, guard=0.02)
    monkeypatch.setenv("HELIJAX_NO_ADAPTIVE", "1")
    assert J.with_adaptive(spec, "fig6c_inertia_map.py", "full") is spec


def test_the_model_reproduces_the_reference_runs_it_was_calibrated_on(monkeypatch):
    """The model, at each run's own probe rate and cache state, gives the runs' measured times back within 30 %:
    quick, the Quickstart run on a Zen 3 the tables come from (306 s), the Zen 4 run of the code before (282 s)
    and the cold and warm runs since the analysis's inputs moved to the second process (312 s and 168 s); full,
    the cold-cache run on a Zen 3 (AVX2) EPYC the jobs' tables come from (661 s), the Zen 4 run of the code before
    it (476 s; the code since is faster, so the model may read low there, not high), and the cold and warm pair
    the analysis's numbers come from (671 s and 503 s), and the cold and warm pair the warm caches' share comes from
    (418 s and 344 s, since the small XLA programs reach the persistent cache). These runs are checked at the
    model of their code (without SINCE_TABLES), the runs since (``..._evidence_warm``, ``..._xla_cache_*``) at
    today's. Without the kernel split (every second scaled by the probe) the Zen 3 run would be announced 41 % high
    on these tables (and was announced at 2.1x its time on the tables before, 1392 s for 661 s)."""
    import json
    from pathlib import Path

    from helijax._report import jobs as J

    here = Path(__file__).resolve().parent.parent / "benchmarks"
    since = J.SINCE_TABLES
    assert since["full"] and since["quick"]  # the change since the tables is in the model
    for mode, files in (("quick", ("results_estimate_quick_zen3.json", "results_estimate_quick_native_floquet.json",
                                   "results_estimate_quick_zen3_inputs_cold.json",
                                   "results_estimate_quick_zen3_inputs_warm.json",
                                   "results_estimate_quick_zen3_evidence_warm.json")),
                        ("full", ("results_estimate_full_zen3.json", "results_estimate_full_native_floquet.json",
                                  "results_estimate_full_zen3_inputs_cold.json",
                                  "results_estimate_full_zen3_inputs_warm.json",
                                  "results_estimate_full_zen3_evidence_warm.json",
                                  "results_estimate_full_zen3_xla_cache_cold.json",
                                  "results_estimate_full_zen3_xla_cache_warm.json"))):
        assert sorted(J.JOB_SECONDS[mode]) == sorted(s for s, _ in J.JOBS)
        jobs = [(script, steps, J.ADAPTIVE_WORK[mode].get(script, 1.0))
                for script, (_, steps) in J.JOB_SECONDS[mode].items()]
        for f in files:
            run = json.loads((here / f).read_text())
            assert run["mode"] == mode
            monkeypatch.setattr(J, "SINCE_TABLES", since if "evidence" in f or "xla_cache" in f else {})
            est = J.expected_from_work(jobs, run["rate_point_steps_per_s"], mode, run.get("warm_caches", False))
            assert abs(est / run["measured_s"] - 1) <= 0.30, (f, est, run["measured_s"])
    monkeypatch.setattr(J, "SINCE_TABLES", {})
    zen3 = json.loads((here / "results_estimate_full_zen3.json").read_text())
    probe_only = (J.expected_from_work(jobs, J.REFERENCE_RATE, "full") - J.SPEC_SECONDS["full"]) \
        * J.REFERENCE_RATE / zen3["rate_point_steps_per_s"] + J.SPEC_SECONDS["full"]
    assert probe_only > 1.3 * zen3["measured_s"]  # 935 s against 661 s: outside the 30 %
    # Each job's entry is the run's seconds (kernel share at REFERENCE_RATE, the rest as measured) over its
    # adaptive share.
    r, R = zen3["rate_point_steps_per_s"], J.REFERENCE_RATE
    for script, j in zen3["jobs"].items():
        ref = j["kernel_s"] * r / R + j["wall_s"] - j["kernel_s"]
        share = J.ADAPTIVE_WORK["full"].get(script, 1.0)
        assert J.JOB_SECONDS["full"][script][0] == pytest.approx(ref / share, abs=0.1), script
        assert J.KERNEL_SHARE["full"][script] == pytest.approx(j["kernel_s"] * r / R / ref, abs=1e-3), script
    # The analysis and its inputs (beside the sweeps) come from the cold and warm pair of full runs of the inputs'
    # change, the warm share from the pair since the small XLA programs reach the persistent cache (each pair the
    # same code and machine, back to back): WARM_REST is the warm run's seconds outside the kernels on the path the
    # analysis waits on (the sweeps' rest, the analysis, the seconds before the first job) over the cold run's.
    def rest(run):
        sweeps = [j for s, j in run["jobs"].items() if s not in run["beside"]]
        return sum(j["wall_s"] - j["kernel_s"] for j in sweeps) + run["analysis_s"] + run["specs_s"]

    cold, warm = (json.loads((here / f"results_estimate_full_zen3_xla_cache_{c}.json").read_text()) for c in ("cold", "warm"))
    assert not cold["warm_caches"] and warm["warm_caches"]
    assert J.WARM_REST == pytest.approx(rest(warm) / rest(cold), abs=0.005)
    cold, warm = (json.loads((here / f"results_estimate_full_zen3_inputs_{c}.json").read_text()) for c in ("cold", "warm"))
    assert not cold["warm_caches"] and warm["warm_caches"]
    assert J.ANALYSIS_SECONDS["full"] == pytest.approx(cold["analysis_s"], abs=0.5)
    assert J.INPUT_SECONDS["full"] == pytest.approx(cold["analysis_inputs_s"], abs=0.5)
    quick = json.loads((here / "results_estimate_quick_zen3_inputs_cold.json").read_text())
    assert J.ANALYSIS_SECONDS["quick"] == pytest.approx(quick["analysis_s"], abs=0.5)
    assert J.INPUT_SECONDS["quick"] == pytest.approx(quick["analysis_inputs_s"], abs=0.5)


def test_warm_caches_shorten_only_what_is_not_kernel_time():
    """Warm caches (the probe's kernel loaded from numba's disk cache) scale every part's seconds outside the
    kernels, and the seconds before the first job, by WARM_REST; the kernels' share stays the probe's. A warm
    estimate is therefore shorter, and by exactly that share (checked part by part against the formula)."""
    from helijax._report import jobs as J

    mode, r = "full", 2.0e7
    work = [(s, steps, J.ADAPTIVE_WORK[mode].get(s, 1.0)) for s, (_, steps) in J.JOB_SECONDS[mode].items()]
    cold, warm = J.expected_from_work(work, r, mode), J.expected_from_work(work, r, mode, warm=True)
    assert 0.0 < J.WARM_REST < 1.0 and warm < cold
    for part in ("fig6c_inertia_map.py", "analysis", "cycles"):
        k = J.KERNEL_SHARE[mode][part]
        s_cold, s_warm = J.seconds_here(100.0, part, r, mode), J.seconds_here(100.0, part, r, mode, warm=True)
        assert s_cold - s_warm == pytest.approx(100.0 * (1 - k) * (1 - J.WARM_REST))
    # The kernels' share alone does not move: at an infinitely fast probe only the rest is left.
    assert J.seconds_here(100.0, "analysis", 1e30, mode, warm=True) == pytest.approx(
        100.0 * (1 - J.KERNEL_SHARE[mode]["analysis"]) * J.WARM_REST)


_FIRST_KERNEL = """
import numpy as np, helijax as hj
from helijax._native.kernel import first_calls
def f(t, y, args):
    return -args * y
r = hj.lyapunov_batch(f, np.ones((4, 2)), np.full(4, 0.5), k=2, in_axes=0,
                      spec=hj.Benettin(dt=1e-2, t_transient=0.0, t_measure=2.0, t_renorm=0.1), backend="native")
assert np.allclose(r.exponents, -0.5, atol=1e-6), r.exponents
print(first_calls())
"""


@pytest.mark.slow
def test_the_probe_tells_a_warm_cache_from_a_cold_one(tmp_path):
    """The estimate's warm switch reads numba's own record: a fresh cache compiles the lane kernel, a second
    process with the same cache loads it (and the kernel is right both times: a linear field's exponents)."""
    import ast
    import os
    import subprocess
    import sys

    env = {**os.environ, "HELIJAX_CACHE_DIR": str(tmp_path / "cache")}
    seen = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", _FIRST_KERNEL], env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        seen.append(ast.literal_eval(r.stdout.strip().splitlines()[-1]))
    assert seen[0]["compiled"] >= 1 and seen[0]["loaded"] == 0, seen
    assert seen[1]["compiled"] == 0 and seen[1]["loaded"] >= 1, seen
