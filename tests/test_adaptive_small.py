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


def test_sequential_ensemble_rows_judge_each_claim_by_a_rule_exact_for_its_design(tmp_path):
    from helijax import _paper as paper
    from helijax import _report as rep
    from helijax._report import fractions as FR
    from helijax._report.ensembles import map_fraction_rows

    # The four marked cells of Fig. 6d on a 2 x 2 grid (their nearest cells), 4 members, a first round of 2.
    ys = sorted({p[0] for p, *_ in paper.FIG6D.values()})[::2]
    zs = sorted({p[1] for p, *_ in paper.FIG6D.values()})[::2]
    spec = hj.SweepSpec("f", axes=(hj.Axis.of("I_y", ys), hj.Axis.of("I_z", zs)), params={"I_x": FIG6_IX},
                        y0=(0.0,) * 5, k=2, dt=2e-3, t_transient=10.0, t_measure=10.0,
                        ensemble=hj.Ensemble(n=4, scale=1e-3, seed=0),
                        adaptive=hj.Sequential(outcome="chaotic", first=2, step=1))
    out = str(tmp_path / "seq.h5")
    hj.run_sweep(spec, out, progress=False)
    ds = hj.load(out)
    seq = FR.sequential_of(ds)
    bare = ds.copy()
    bare.attrs = {}
    assert seq == spec.adaptive and FR.sequential_of(bare) is None
    rows = map_fraction_rows(ds)
    region, cells = rows[0], rows[1:]
    # The pooled claim: only the first round (2 members at each of 4 cells), whatever ran later.
    assert re.search(r"M = 8\b", region.helijax) and "first round's 2 members per cell" in region.reason
    for (name, ((iy, iz), claim, _, _)), row in zip(paper.FIG6D.items(), cells):
        if claim == "chaotic":  # the stopping rule's own claim: its stored verdict and its z
            code = int(ds.sequential_verdict.sel(I_y=ys[int(np.argmin(np.abs(np.array(ys) - iy)))],
                                                 I_z=zs[int(np.argmin(np.abs(np.array(zs) - iz)))]).values)
            assert row.verdict == {1: "agrees", -1: "differs", 0: "mixed"}[code]
            assert "the sequential rule's verdict" in row.reason and "(sequential)" in row.helijax
        else:
            assert "first round's 2 members" in row.reason and re.search(r"M = 2\b", row.helijax)
    assert "sampled sequentially" in FR.ensemble_text(ds) and "members run" in FR.ensemble_text(ds)
    # A fixed ensemble's rows are unchanged: no note, every member.
    fixed = str(tmp_path / "fixed.h5")
    hj.run_sweep(dataclasses.replace(spec, adaptive=None), fixed, progress=False)
    frow = map_fraction_rows(hj.load(fixed))
    assert re.search(r"M = 16\b", frow[0].helijax) and "sequentially" not in frow[0].reason
    assert rep.Row is type(frow[0])


def test_the_time_estimate_is_its_model_on_the_measured_rate():
    from helijax._report import jobs as J
    from helijax.sweeps import fig6c_fractions, fig6c_inertia_map

    specs = {"fig6c_inertia_map.py": J.with_adaptive(fig6c_inertia_map.build(200), "fig6c_inertia_map.py", "full"),
             "fig6c_fractions.py": J.with_adaptive(fig6c_fractions.build(24), "fig6c_fractions.py", "full")}
    assert isinstance(specs["fig6c_inertia_map.py"].adaptive, hj.Refinement)
    r = 3.0e7
    est = J.expected_seconds(specs, r, "full")
    # By hand: 200 x 200 points x 500k steps, and 24 x 24 cells x 16 members x 500k steps.
    map_steps, ens_steps = 200 * 200 * 500_000, 24 * 24 * 16 * 500_000
    work = (map_steps * J.WORK_SHARE["full"].get("fig6c_inertia_map.py", 1.0) * J.ADAPTIVE_WORK["full"]["fig6c_inertia_map.py"]
            + ens_steps * J.WORK_SHARE["full"].get("fig6c_fractions.py", 1.0) * J.ADAPTIVE_WORK["full"]["fig6c_fractions.py"]
            + 2 * J.JOB_STEPS + J.ANALYSIS_STEPS["full"])
    assert est == pytest.approx(J.SPEC_SECONDS["full"] + work / r, rel=1e-12)
    # Twice the rate: the machine-dependent part halves; without the adaptivity, the map costs its share's inverse.
    assert J.expected_seconds(specs, 2 * r, "full") - J.SPEC_SECONDS["full"] == pytest.approx(
        (est - J.SPEC_SECONDS["full"]) / 2)
    plain = {**specs, "fig6c_inertia_map.py": dataclasses.replace(specs["fig6c_inertia_map.py"], adaptive=None)}
    extra = map_steps * J.WORK_SHARE["full"].get("fig6c_inertia_map.py", 1.0) * (
        1 - J.ADAPTIVE_WORK["full"]["fig6c_inertia_map.py"])
    assert J.expected_seconds(plain, r, "full") - est == pytest.approx(extra / r)
    # A spec the tables do not know: the refinement's planned minimum, coarse grid (26 of 200 per axis) + guard.
    s = dataclasses.replace(specs["fig6c_inertia_map.py"], adaptive=hj.Refinement(coarse=8, guard=0.02))
    assert J.adaptive_share(s, "mine.py", "full") == pytest.approx((26 / 200) ** 2 + 0.02)
    assert J.adaptive_share(specs["fig6c_fractions.py"], "mine.py", "full") == pytest.approx(6 / 16)
    with pytest.raises(hj.SweepError, match="needs a measured rate > 0") as e:
        J.expected_seconds(specs, 0.0, "full")
    assert "\n" not in str(e.value)
    line = __import__("helijax._report.reproduce", fromlist=["x"]).announcement("full", "o", 270.0, 4.1e7, 1.2)
    assert line.startswith("helijax reproduce --full: expected about 4.5 min") and "41 M point-steps/s" in line
