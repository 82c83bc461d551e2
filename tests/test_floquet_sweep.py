"""The sweep output ``floquet``: regimes re-decided by the Floquet multipliers inside the tiles (issue 22).

Textbook fields first (exact answers), then the helicopter's slow-cycle points (slow tier).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import helijax as hj
from helijax._bifurcation.shooting import CycleStatus
from helijax._sweep import _in_process
from helijax._sweep.spec import EVIDENCE_OUTPUTS, OUTPUTS

R = hj.Regime
WITH_FLOQUET = OUTPUTS + EVIDENCE_OUTPUTS + ("floquet",)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HopfParams:
    mu: float = 0.01
    w: float = 1.0


def hopf_field(t, y, p):
    """The Hopf normal form: the cycle r = sqrt(mu), period 2 pi / w, nontrivial multiplier exp(-4 pi mu / w)."""
    x, z = y[0], y[1]
    r2 = x * x + z * z
    return jnp.stack([p.mu * x - p.w * z - x * r2, p.w * x + p.mu * z - z * r2])


hopf = hj.Model("hopf", hopf_field, HopfParams(), ("x", "z"))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TorusParams:
    w2: float = 2.0 ** 0.5


def torus_field(t, y, p):
    """Two Hopf oscillators (mu = 1) at frequencies 1 and w2: an attracting 2-torus, no attracting cycle.

    The state is (s, z1, x2, z2) with s = x1 + x2, so that the evidence's observable s carries both frequencies.
    """
    x2, z2 = y[2], y[3]
    x1, z1 = y[0] - x2, y[1]

    def osc(x, z, w):
        r2 = x * x + z * z
        return x - w * z - x * r2, w * x + z - z * r2
    dx1, dz1 = osc(x1, z1, 1.0)
    dx2, dz2 = osc(x2, z2, p.w2)
    return jnp.stack([dx1 + dx2, dz1, dx2, dz2])


torus = hj.Model("torus", torus_field, TorusParams(), ("s", "z1", "x2", "z2"))


def hopf_spec(**kw):
    # Started at 3x the cycle's radius: after 100 + 100 s the amplitude is still converging (the evidence:
    # undetermined or periodic), the exponents put L2 = -2 mu near or inside the zero band 3/T.
    kw = {"axes": (hj.Axis.of("mu", [0.01, 0.02]),), "params": {"w": 1.0}, "y0": (0.3, 0.0), "model": hopf, "k": 2,
          "dt": 0.01, "t_transient": 100.0, "t_measure": 100.0, "outputs": WITH_FLOQUET, **kw}
    return hj.SweepSpec("hopf", **kw)


@pytest.fixture(scope="module")
def hopf_map(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("fq") / "hopf.h5")
    hj.run_sweep(hopf_spec(), out, progress=False)
    return hj.load(out)


def test_hopf_normal_form_sweep_gets_the_exact_period_and_multiplier(hopf_map):
    ds = hopf_map
    mu = ds.mu.values
    assert list(ds.floquet_status.values) == [CycleStatus.CONVERGED] * 2
    assert list(ds.regime.values) == [R.PERIODIC] * 2
    # Exact: T = 2 pi / w and the nontrivial multiplier exp(-2 mu T); RK4's error at h <= 0.01 is ~1e-10.
    assert np.allclose(ds.floquet_period.values, 2 * np.pi, rtol=1e-8, atol=0)
    assert np.allclose(ds.floquet_max_abs.values, np.exp(-4 * np.pi * mu), rtol=1e-7, atol=0)
    assert np.allclose(ds.floquet_angle.values, 0.0, atol=1e-6)  # a real multiplier
    assert np.allclose(ds.cycle_convergence_time.values, 1 / (2 * mu), rtol=1e-6)
    assert (ds.floquet_trivial_error.values < 1e-8).all()
    assert list(ds.floquet_verdict.values) == [1, 1]
    # The exponents' own label is kept beside the decided one: information is never overwritten.
    assert "regime_exponents" in ds and set(ds.regime_exponents.values) <= {R.PERIODIC, R.QUASI_PERIODIC}
    assert ds.floquet_status.attrs["flag_meanings"].split()[0] == "converged"


# Tier 2: a second sweep compile (16 s); the Hopf sweep test covers the output in tier 1.
@pytest.mark.slow
def test_a_torus_stays_quasi_periodic(tmp_path):
    """An attracting 2-torus has no attracting cycle: the multipliers leave its label (two base frequencies)."""
    spec = hj.SweepSpec("torus", axes=(hj.Axis.of("w2", [2 ** 0.5, 5 ** 0.5]),), y0=(1.5, 0.0, 0.5, 0.0),
                        model=torus, k=3, dt=0.01, t_transient=50.0, t_measure=200.0, outputs=WITH_FLOQUET)
    out = str(tmp_path / "t.h5")
    hj.run_sweep(spec, out, progress=False)
    ds = hj.load(out)
    assert list(ds.regime_exponents.values) == [R.QUASI_PERIODIC] * 2
    assert (ds.regime_evidence.values & int(hj.EvidenceFlag.TWO_BASE)).all()
    assert list(ds.regime.values) == [R.QUASI_PERIODIC] * 2
    assert (ds.floquet_verdict.values != 1).all()  # no attracting cycle claimed


def test_a_sweep_with_floquet_resumes_after_a_crash_to_the_same_bits(tmp_path):
    spec = hopf_spec(tile_size=1)
    full, crashed = str(tmp_path / "full.h5"), str(tmp_path / "crashed.h5")
    hj.run_sweep(spec, full, progress=False)

    def one_tile_then_crash(runner, todo):
        for i, item in enumerate(_in_process(runner, todo)):
            yield item
            raise RuntimeError("killed")
    with pytest.raises(RuntimeError, match="killed"):
        hj.run_sweep(spec, crashed, progress=False, executor=one_tile_then_crash)
    assert hj.run_sweep(spec, crashed, resume=True, progress=False)["points"] == 1
    a, b = hj.load(full), hj.load(crashed)
    for v in ("regime", "regime_exponents", "floquet_period", "floquet_max_abs", "floquet_status"):
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)


def test_floquet_without_the_evidence_is_refused_in_one_line():
    with pytest.raises(hj.SweepError, match="'floquet' needs the evidence outputs") as e:
        hopf_spec(outputs=OUTPUTS + ("floquet",))
    assert "\n" not in str(e.value)
    with pytest.raises(hj.SweepError, match="unknown output 'floquett'.*did you mean 'floquet'"):
        hopf_spec(outputs=OUTPUTS + ("floquett",))


SLOW_CYCLES = [(0.1, 0.2), (0.1, 0.25), (0.15, 0.25)]


@pytest.mark.slow  # a 500 + 500 s map of four helicopter points and the cycles' compile: ~1 min
def test_a_sweep_with_floquet_labels_the_three_slow_cycles_periodic(tmp_path):
    """Issue 22: at (I_y, I_z) = (0.1, 0.2), (0.1, 0.25), (0.15, 0.25), I_x = 0.29, dt 2e-3, 500 + 500 s from the
    origin, the exponents say quasi-periodic; the stored Floquet output says periodic (attracting cycles)."""
    spec = hj.SweepSpec("slow", axes=(hj.Axis.of("I_y", [0.1, 0.15]), hj.Axis.of("I_z", [0.2, 0.25])),
                        params={"I_x": 0.29}, k=3, dt=2e-3, t_transient=500.0, t_measure=500.0,
                        outputs=hj.DEFAULT_OUTPUTS + ("floquet",))  # every other setting the default
    out = str(tmp_path / "slow.h5")
    hj.run_sweep(spec, out, progress=False)
    ds = hj.load(out)
    for iy, iz in SLOW_CYCLES:
        p = ds.sel(I_y=iy, I_z=iz)
        assert int(p.regime_exponents) == R.QUASI_PERIODIC, (iy, iz)
        assert int(p.regime) == R.PERIODIC, (iy, iz)
        assert int(p.floquet_status) == CycleStatus.CONVERGED and int(p.floquet_verdict) == 1
        assert 0.99 < float(p.floquet_max_abs) < 1 and float(p.cycle_convergence_time) > 50


def test_the_report_rows_come_from_the_maps_own_floquet_output(hopf_map):
    from types import SimpleNamespace

    from helijax._report.floquet import add_floquet_rows, floquet_counts
    from helijax._report.tables import Row

    ds = hopf_map
    c = floquet_counts(ds)
    green = int((ds.regime_exponents.values == R.QUASI_PERIODIC).sum())
    assert c["green"]["n"] == green and c["periodic_found"] == c["qu"]["after"].get("periodic", {}).get("count", 0)
    if green:
        assert c["green"]["after"]["periodic"]["count"] == green  # every one of them has an attracting cycle
    ctx = SimpleNamespace(rows=[], sections=[])
    add_floquet_rows(ctx, Row, ds, "test settings")
    assert ctx.sections and all("rule (helijax._bifurcation.floquet)" in r.reason for r in ctx.rows)
    for r in ctx.rows:
        assert r.verdict in ("agrees", "differs", "unresolved") and "[" in r.helijax  # Wilson intervals
    # The evidence's own row still counts the evidence's labels, not the multipliers' (regime is re-decided).
    from helijax._analysis.regimes import refine_regime
    from helijax._report.evidence import evidence_label

    ev = refine_regime(ds.regime_exponents.values, np.maximum(ds.regime_evidence.values, 0))[0]
    np.testing.assert_array_equal(evidence_label(ds), ev)
    # A map without the output gets no rows.
    ctx = SimpleNamespace(rows=[], sections=[])
    add_floquet_rows(ctx, Row, ds.drop_vars(["floquet_status"]), "s")
    assert ctx.rows == [] and ctx.sections == []


def test_a_forced_field_is_not_examined():
    """A cycle of a periodically forced field is no fixed point of the autonomous flow the shooting integrates:
    the tile's check leaves such lanes out (status -1, label kept), and only them."""
    from helijax._sweep.tiles import TileRunner

    spec = hj.SweepSpec("forced", axes=(hj.Axis.of("gamma", [0.0, 0.3]),), model=hj.models.duffing,
                        params={"delta": 0.3, "omega": 1.2}, y0=(1.0, 0.0), k=2, dt=0.01, t_transient=20.0,
                        t_measure=20.0, outputs=WITH_FLOQUET)
    runner = TileRunner(spec)
    params = spec.make_params(gamma=np.array([0.0, 0.3]))
    y = np.array([[0.5, 0.2], [0.5, 0.2]])
    assert list(runner._autonomous(y, params)) == [True, False]
