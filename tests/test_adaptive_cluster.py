"""Adaptive sweeps on a real Dask LocalCluster of 2 worker processes (issue 27): the same bits as in-process.

A refined map's rounds and a sequential ensemble's looks go to the workers as chunks of flat lane
indices, like tiles; the plan runs in the driver, so the rounds, the computed points and every
output must be bit for bit those of the in-process run.
"""

from __future__ import annotations

import numpy as np
import pytest

import helijax as hj

DUFFING = dict(model="helijax.models:duffing", equilibria={"left": (-1.0, 0.0), "right": (1.0, 0.0)}, k=2,
               dt=0.01, t_transient=50.0, t_measure=50.0, t_renorm=0.1, n_blocks=10, tile_size=64)


def assert_same_bits(a: str, b: str) -> None:
    x, y = hj.load(a), hj.load(b)
    assert set(x.data_vars) == set(y.data_vars)
    for v in x.data_vars:
        p, q = x[v].values, y[v].values
        assert p.dtype == q.dtype and p.shape == q.shape and p.tobytes() == q.tobytes(), f"{v} differs in its bits"
    for k in ("adaptive_points_computed", "adaptive_rounds", "adaptive_guard_mismatches", "adaptive_members_run"):
        assert x.attrs.get(k) == y.attrs.get(k), k


@pytest.fixture(scope="module")
def local2():
    with hj.DaskExecutor(workers=2) as ex:
        yield ex


@pytest.mark.slow  # tier 2 (README): a LocalCluster of 2 workers
@pytest.mark.parametrize("kind", ["refinement", "sequential"])
def test_adaptive_sweep_on_dask_equals_in_process_to_the_last_bit(local2, kind, tmp_path):
    if kind == "refinement":
        spec = hj.SweepSpec("d", axes=(hj.Axis.linspace("x", -2.0, 2.0, 33), hj.Axis.linspace("v", -2.0, 2.0, 33)),
                            adaptive=hj.Refinement(coarse=8, compare="attractor", guard=0.05), **DUFFING)
    else:
        spec = hj.SweepSpec("d", axes=(hj.Axis.linspace("delta", 0.1, 0.5, 5),), y0=(0.3, 0.0),
                            ensemble=hj.Ensemble(n=12, scale=1.5, seed=3), **{k: v for k, v in DUFFING.items()
                                                                                if k != "equilibria"},
                            adaptive=hj.Sequential(outcome="sink", first=4, step=4, full_at=[(0.3,)]))
    here, there = str(tmp_path / "here.h5"), str(tmp_path / "dask.h5")
    hj.run_sweep(spec, here, progress=False)
    summary = hj.run_sweep(spec, there, progress=False, executor=local2)
    assert summary["complete"] and summary["executor"] == "dask-local" and summary["workers"] == 2
    assert_same_bits(here, there)
    ds = hj.load(there)
    if kind == "refinement":
        comp = ds.computed.values > 0
        assert 0 < comp.sum() < comp.size  # it refined, it did not compute everything
    else:
        assert ds.members_used.values[2] == 12 and ds.members_used.values.sum() < 5 * 12
