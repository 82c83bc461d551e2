"""Sequential ensembles on pooled claims (issue 27): the report's window and control claims decided by the
stopping rule over groups of cells (``Sequential(pools=...)``), its false-verdict rate by simulation, the
report's rows on such a file, and the one-line errors. Pure arrays except one Duffing sweep."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import helijax as hj
from helijax._analysis.regimes import Regime as R
from helijax._analysis.sequential import AGREES, DIFFERS, MIXED, OPEN, crossing_probability, looks, stopping_rule
from helijax._analysis.stats import effective_size, wilson
from helijax._sweep.rounds import EnsemblePlan, Sequential, pool_decision, pool_mask, pooled_share

POOLS = [{"outcome": "chaotic", "within": [[0.2, 0.5]]},
         {"outcome": ["periodic", "quasi_periodic"], "within": [[0.5, 0.7]]},
         {"outcome": "sink", "within": [[0.2, 0.5], [0.5, 0.7]], "outside": True}]


def drive(plan, codes):
    """Run a plan on fixed per-lane outcomes ``codes`` (cells, members); the lanes each round asked for."""
    asked = []
    while (f := plan.next_round()) is not None:
        asked.append(f)
        plan.take(f, {"regime": codes.reshape(-1)[f]})
    return asked


def test_pooled_share_counts_each_member_once():
    hit = np.array([[1, 0, 1, 0], [1, 0, 0, 0], [1, 1, 0, 0]], bool)  # 3 cells x 4 members
    ok = np.ones_like(hit)
    ok[:, 3] = False  # member 3 never counted: not a draw
    ok[2, 2] = False
    count, n, runs, hits = pooled_share(hit, ok)
    assert (runs, hits, n) == (8, 5, 3.0) and count == pytest.approx(5 / 8 * 3)
    # batched, as the simulation uses it
    c2, n2, _, _ = pooled_share(np.stack([hit, ~hit]), np.stack([ok, ok]))
    assert n2.tolist() == [3.0, 3.0] and c2 == pytest.approx([15 / 8, 9 / 8])
    assert pool_mask(((("sink",), ((0.2, 0.5),), True)), [0.1, 0.2, 0.5, 0.6]).tolist() == [True, False, False,
                                                                                             True]


def test_pools_stop_where_their_claim_is_decided_and_cells_in_none_run_the_first_round():
    x = np.array([0.1, 0.3, 0.4, 0.5, 0.6, 0.9])  # 0.5 is in both windows (closed intervals, like the report)
    M = 32
    codes = np.full((6, M), int(R.UNBOUNDED))
    codes[[1, 2]] = R.CHAOTIC  # the chaotic window: every run chaotic -> agrees at the first look
    # the periodic window (0.5, 0.6): every member periodic at 0.6 and chaotic at 0.5: p = 1/2 exactly
    codes[4] = R.PERIODIC
    codes[3] = R.CHAOTIC
    seq = Sequential(outcome=None, first=8, step=8, pools=POOLS)
    plan = EnsemblePlan(seq, (6,), M, values=[x])
    asked = drive(plan, codes)
    z = plan.rule.zs[0]
    assert 8 / (8 + z * z) > 0.5  # 8 of 8 members alike exclude 1/2 at the first look (Wilson at z)
    chaos, per, sink = plan.pool_verdict.tolist()
    assert chaos == AGREES and plan.pool_look[0] == 0
    assert sink == DIFFERS and plan.pool_look[2] == 0  # outside (0.1, 0.9): no sink at all
    # p = 1/2 exactly: never decided, the whole budget, MIXED at the last look
    assert per == MIXED and plan.pool_look[1] == len(plan.rule.ns) - 1
    # 0.5 belongs to the chaotic pool (decided) and the periodic one (open): it runs while either is open
    assert plan.used.tolist() == [8, 8, 8, M, M, 8]
    assert sum(a.size for a in asked) == plan.used.sum() and len(asked) == len(plan.rule.ns)
    # the report's replay of the rule on the file gives the plan's verdict and look
    for i, c in enumerate(plan.pools):
        hit = np.isin(codes[c], plan.pool_codes[i])
        v, k = pool_decision(plan.rule, hit, plan.lane_ok[c])
        assert (v, k) == (plan.pool_verdict[i], plan.pool_look[i])
    recs = plan.pool_records()
    assert [r["members"] for r in recs] == [8, M, 8] and recs[1]["runs"] == 2 * M and recs[1]["hits"] == M
    # no claim at all: the first round only, except the full_at cells (every value of a None coordinate)
    plan = EnsemblePlan(Sequential(outcome=None, first=8, full_at=[(0.4, None)]), (6, 2), M,
                        values=[x, np.array([200.0, 210.0])])
    asked = drive(plan, np.zeros((12, M), int))
    assert len(asked) == 1 and plan.used.reshape(6, 2).tolist() == [[8, 8], [8, 8], [M, M], [8, 8], [8, 8], [8, 8]]
    ds, _, attrs = plan.derived(("x", "t"))
    assert "sequential_verdict" not in ds and "no claim" in attrs["adaptive"]


def test_pooled_rule_false_verdict_rate_is_at_most_five_percent_for_clustered_runs():
    """Simulation at p = theta (and beside it) with runs correlated within members (the intraclass
    correlation r): the rule's statistic counts each member once, so its error stays at or below the
    exact binomial calibration for every r; Kish's effective size with an estimated r does not (below)."""
    rng = np.random.default_rng(27)
    trials = 8000
    se = np.sqrt(0.05 * 0.95 / trials)
    for first, step, M, theta in ((8, 8, 32, 0.5), (6, 6, 32, 0.5), (4, 4, 16, 0.3)):
        rule = stopping_rule(looks(first, step, M), theta)
        for G in (1, 4, 16):
            for r in (0.0, 0.5, 1.0):
                for p in (theta, theta - 0.1, theta + 0.1):
                    shared = rng.random((trials, 1, M)) < p
                    hit = np.where(rng.random((trials, G, M)) < r, shared, rng.random((trials, G, M)) < p)
                    verdict = np.full(trials, OPEN)
                    for k, n in enumerate(rule.ns):
                        count, m, _, _ = pooled_share(hit[..., :n], np.ones((trials, G, n), bool))
                        v = rule.decide(count, m, k)
                        new = (verdict == OPEN) & (v != OPEN)
                        verdict[new] = v[new]
                    false = (np.mean(verdict == AGREES) if p <= theta else 0.0) + \
                        (np.mean(verdict == DIFFERS) if p >= theta else 0.0)
                    assert false <= max(rule.error_at_theta, 0.0) + 3 * se, (first, step, M, theta, G, r, p, false)
    # Without the spending correction (z = 1.96 at each of the 4 looks) the exact error at p = theta is 16 %:
    ns = looks(8, 8, 32)
    assert sum(crossing_probability(ns, np.full(len(ns), 1.959963984540054), 0.5, 0.5)) > 0.15
    # and Kish's effective size estimated from the data (the fixed rows' rule) at the calibrated z is not
    # safe under the looks: with 16 cells at r = 0.5 it makes about 9 % false verdicts.
    rule = stopping_rule(ns, 0.5)
    shared = rng.random((2000, 1, 32)) < 0.5
    hit = np.where(rng.random((2000, 16, 32)) < 0.5, shared, rng.random((2000, 16, 32)) < 0.5)
    false = 0
    for h in hit:
        for k, n in enumerate(ns):
            ne = effective_size(h[:, :n])
            lo, hi = wilson(h[:, :n].mean() * ne, ne, rule.zs[k])
            if lo > 0.5 or hi < 0.5:
                false += 1
                break
    assert false / 2000 > 0.06
    # The statistic is the exact binomial at r = 1 (every member's runs alike): a unanimous member count.
    hit = np.repeat(np.array([[1, 1, 0, 1, 1, 1, 1, 1]], bool), 5, axis=0)
    count, m, _, _ = pooled_share(hit, np.ones_like(hit))
    assert (count, m) == (7.0, 8.0)


def test_report_rows_of_a_pooled_file_take_the_rules_verdict_and_the_first_round_elsewhere():
    from helijax._report import fractions as FR
    from helijax._report.tables import Row

    x = np.array([0.1, 0.3, 0.4, 0.6, 0.9])
    M = 16
    codes = np.full((5, M), int(R.SINK))
    codes[[1, 2], :] = R.CHAOTIC
    codes[2, ::2] = R.PERIODIC  # (0.3, 0.4) pooled: 3/4 of the runs chaotic, each member's share 1/2 or 1
    seq = Sequential(outcome=None, first=4, step=4, pools=POOLS[:1] + [POOLS[2]])
    plan = EnsemblePlan(seq, (5,), M, values=[x])
    drive(plan, codes)
    run = plan.computed.reshape(5, M)
    valid = run.copy()  # members not run do not count (their fill)
    recs = plan.pool_records()
    row = FR.window_row(Row, "w", (0.2, 0.5), x, np.where(run, codes, -1), valid, [R.CHAOTIC], "s", "x", seq=seq,
                        pool=recs[0])
    want = {AGREES: "agrees", DIFFERS: "differs", MIXED: "mixed"}[int(plan.pool_verdict[0])]
    assert row.verdict == want and "sequential" in row.helijax and "look" in row.reason
    k = int(plan.pool_look[0])
    n = plan.rule.ns[k]
    lo, hi = wilson(0.75 * n, n, plan.rule.zs[k])  # 3/4 of the pooled runs, n members (one draw each)
    assert f"[{float(lo):.2f}, {float(hi):.2f}]" in row.helijax and f"M = {2 * n} runs of {n} members" in row.helijax
    assert "first round's 4 members" in row.reason and "first round per point" in row.helijax
    bad = FR.window_row(Row, "w", (0.2, 0.5), x, np.where(run, codes, -1), valid, [R.CHAOTIC], "s", "x", seq=seq,
                        pool={**recs[0], "verdict": 5})  # a stored verdict the replay does not give
    assert bad.verdict == "unresolved" and "differs from the rule replayed" in bad.reason
    # the outside claim: all sinks -> agrees before the budget
    out = FR.outside_row(Row, "o", x, np.where(run, codes, -1), valid, [(0.2, 0.5), (0.5, 0.7)], "s", seq=seq,
                         pool=recs[1])
    n = plan.rule.ns[int(plan.pool_look[1])]  # 0.1 and 0.9, all sinks: decided before the budget
    assert out.verdict == "agrees" and n < M and f"M = {2 * n} runs of {n} members" in out.helijax
    # a claim the design did not pool: the first round's fixed sample, with its note
    other = FR.window_row(Row, "w", (0.2, 0.5), x, np.where(run, codes, -1), valid, [R.PERIODIC], "s", "x",
                          seq=seq, pool=None)
    assert "M = 8 over 2 points" in other.helijax and "first round's 4 members per cell" in other.reason
    # the control table: every member at the full_at cells, the first round elsewhere
    cseq = Sequential(outcome=None, first=2, full_at=[(7.0, None)])
    v = FR.design_valid(np.ones((3, 2, 4), bool), cseq, (np.array([4.0, 7.0, 10.0]), np.array([200.0, 210.0])))
    assert v.sum(axis=(1, 2)).tolist() == [4, 8, 4]
    assert FR.fixed_mask(cseq, (np.array([4.0, 7.0, 10.0]), np.array([200.0, 210.0])))[1].all()


def test_the_reproductions_pools_are_the_report_rows_claims():
    from helijax._report import fractions as FR
    from helijax._report.ensembles import WINDOW_CLAIMS
    from helijax._report.jobs import ADAPTIVE
    from helijax._sweep.refinement import refinement_from

    for stem, (claim_sets, _) in WINDOW_CLAIMS.items():
        for mode in ("quick", "full"):
            seq = refinement_from(ADAPTIVE[f"{stem}.py"][mode])
            for printed, names, _ in claim_sets:
                claimed = [R[n.upper()] for n in names]
                assert any({int(R[o.upper()]) for o in p[0]} == {int(c) for c in claimed} and p[1] == (printed,)
                           for p in seq.pools), (stem, printed)
            assert any(p[2] and p[1] == tuple(c[0] for c in claim_sets) and p[0] == ("sink",) for p in seq.pools)
    seq = refinement_from(ADAPTIVE["fig7_control_probability.py"]["full"])
    assert not seq.pools and not seq.outcomes and {p[0] for p in seq.full_at} == {7.0, 18.0}
    assert FR.pool_record(type("D", (), {"attrs": {}})(), None, [R.SINK], [(0, 1)]) is None


@pytest.mark.slow  # tier 2: one Duffing ensemble sweep (its kernel compiled, 10-25 s on 2 loaded cores)
def test_a_pooled_duffing_ensemble_runs_its_rounds_through_the_driver(tmp_path):
    from test_adaptive import DUFFING

    ens = hj.Ensemble(n=16, around=(0.9, 0.0), scale=0.05, seed=1)
    base = hj.SweepSpec("d", axes=(hj.Axis.linspace("delta", 0.2, 0.4, 3),), ensemble=ens,
                        **{k: v for k, v in DUFFING.items() if k != "equilibria"})
    seq = Sequential(outcome=None, first=8, step=8, pools=[{"outcome": "sink", "within": [[0.2, 0.35]]}])
    out = str(tmp_path / "p.h5")
    hj.run_sweep(dataclasses.replace(base, adaptive=seq), out, progress=False)
    ds = hj.load(out)
    import json

    rec = json.loads(ds.attrs["sequential_pools_json"])[0]
    assert rec["cells"] == 2 and ds.members_used.values[2] == 8  # 0.4 is in no pool: the first round only
    assert ds.members_used.values[0] == ds.members_used.values[1] == rec["members"]
    assert (ds.regime.values[2, 8:] == -1).all() and (ds.regime.values[2, :8] >= 0).all()
    assert rec["verdict"] in (AGREES, DIFFERS, MIXED)


def test_pooled_specs_survive_the_trip_to_dask_workers_and_a_file_config():
    from helijax._sweep.dask import spec_from_json, spec_to_json
    from helijax._sweep.refinement import refinement_from

    ens = hj.Ensemble(n=16)
    for seq in (Sequential(outcome=None, pools=POOLS), Sequential(outcome=None, full_at=[(7.0, None)])):
        spec = hj.SweepSpec("d", axes=(hj.Axis.linspace("I_z", 0.2, 0.7, 3), hj.Axis.of("t_on", [200.0, 210.0])),
                            ensemble=ens, adaptive=seq)
        assert spec_from_json(spec_to_json(spec)) == spec
        assert refinement_from(seq.to_dict()) == seq and hash(seq) == hash(refinement_from(seq.to_dict()))


@pytest.mark.parametrize("kw, match", [
    (dict(pools=POOLS), r"give outcome .* or pools .*, not both"),
    (dict(outcome=None, pools=[{"outcome": "spin", "within": [[0, 1]]}]), r"pool outcome 'spin' is not a regime"),
    (dict(outcome=None, pools=[{"outcome": "sink", "within": [[1, 0]]}]), r"lo <= hi"),
    (dict(outcome=None, pools=[{"outcome": "sink", "within": [[0, 1]], "side": 1}]), r"unknown key 'side'"),
    (dict(outcome=None, pools=[{"outcome": "sink"}]), r"needs an outcome and intervals"),
    (dict(outcome=None, pools={"outcome": "sink", "within": [[0, 1]]}), r"must be a list of pools"),
    (dict(outcome=None, pools=[{"outcome": "sink", "within": [0, 1]}]), r"pairs \[lo, hi\]"),
    (dict(outcome=None, full_at=[("a", None)]), r"full_at must be points"),
])
def test_bad_pool_input_is_one_line(kw, match):
    with pytest.raises(hj.SweepError, match=match) as e:
        Sequential(**kw)
    assert "\n" not in str(e.value)
