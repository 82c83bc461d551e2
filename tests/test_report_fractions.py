"""The report's ensemble rows: windows, regions and control outcomes as probabilities with Wilson intervals,
and the same verdicts from the native and the XLA backend."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import helijax as hj
from helijax._report import fractions as FR
from helijax import _report as rep
from helijax._analysis.regimes import Regime as R
from helijax._sweep.scripts import load_sweep_script

SWEEPS = Path(__file__).resolve().parent.parent / "sweeps"
ENSEMBLE_SCRIPTS = ("fig6a_fractions.py", "fig6b_fractions.py", "fig6c_fractions.py", "fig7_control_probability.py")


def member_ds(axes, codes, extra=None, ensemble=None):
    dims = [n for n, _ in axes]
    cfg = {"ensemble": ensemble or {"n": codes.shape[-1], "scale": 1e-3, "seed": 0, "around": None, "lo": None},
           "y0": [0.0] * 5}
    ds = xr.Dataset({"regime": ((*dims, "member"), np.asarray(codes, np.int8))},
                    coords={n: np.asarray(v, float) for n, v in axes}, attrs={"config_json": json.dumps(cfg)})
    for k, v in (extra or {}).items():
        ds[k] = v
    return ds


def test_a_window_pools_its_points_and_a_patchy_window_shows():
    x = np.round(np.linspace(0.22, 0.25, 7), 4)  # 0.22 0.225 ... 0.25
    chaotic = np.array([0, 30, 31, 6, 30, 29, 0])  # of 32; 0.235 mostly periodic
    codes = np.full((7, 32), int(R.PERIODIC))
    for i, c in enumerate(chaotic):
        codes[i, :c] = R.CHAOTIC
    codes[2, -1] = R.DIVERGED  # a numerical failure: left out of M
    ds = member_ds([("I_z", x)], codes)
    c, v = FR.outcomes(ds)
    row = FR.window_row(rep.Row, "w", (0.231, 0.245), x, c, v, [R.CHAOTIC], "s", "I_z")
    # Inside: 0.235, 0.24, 0.245 -> 6 + 30 + 29 chaotic of 32 + 32 + 32 members.
    assert row.verdict == "agrees" and "M = 96 over 3 points (agrees 2, differs 1)" in row.helijax
    assert "p 0.68 [0.58, 0.76]" in row.helijax
    assert "chaotic the majority at I_z in [0.2250, 0.2450]" in row.helijax
    # The claim that the window is periodic: the same members, the other verdict.
    assert FR.window_row(rep.Row, "w", (0.231, 0.245), x, c, v, [R.PERIODIC], "s", "I_z").verdict == "differs"
    # A window only over the patchy point: the interval straddles 1/2 -> mixed, never a coin flip of agree/differ.
    mixed = FR.window_row(rep.Row, "w", (0.2325, 0.2375), x, np.where(c == R.CHAOTIC, c, R.CHAOTIC * (
        np.arange(32) < 16)), v, [R.CHAOTIC], "s", "I_z")
    assert mixed.verdict == "mixed" and "M = 32" in mixed.helijax
    assert FR.window_row(rep.Row, "w", (0.3, 0.4), x, c, v, [R.CHAOTIC], "s", "I_z").verdict == "unresolved"
    out = FR.outside_row(rep.Row, "o", x, c, v, [(0.231, 0.245)], "s")
    assert out.verdict == "differs" and "M = 127 over 4 points" in out.helijax  # 0.22 0.225 0.23 0.25: 66 periodic, 61 chaotic
    assert "periodic 0.52 [0.43, 0.60], chaotic 0.48 [0.40, 0.57]" in out.reason and "1 failed members left out" in out.helijax


def test_settled_regime_is_the_outcome_and_the_ensemble_is_read_from_the_config():
    codes = np.full((2, 8), int(R.TRANSIENT))
    settled = np.full((2, 8), int(R.PERIODIC))
    ds = member_ds([("I_z", [0.23, 0.24])], codes,
                   {"settled_regime": (("I_z", "member"), settled.astype(np.int8))})
    c, v = FR.outcomes(ds)
    assert np.all(c == R.PERIODIC) and v.all()
    assert FR.ensemble_text(ds) == "8 members within 0.001 of the origin, seed 0"
    plain = xr.Dataset({"regime": (("I_z",), np.zeros(2, np.int8))})
    with pytest.raises(ValueError, match="no member dimension"):
        FR.outcomes(plain)


def test_cell_and_control_rows():
    iy, iz = np.array([0.1, 0.24, 0.5]), np.array([0.1, 0.24, 0.5])
    codes = np.full((3, 3, 16), int(R.UNBOUNDED))
    codes[1, 1, :13] = R.CHAOTIC
    ds = member_ds([("I_y", iy), ("I_z", iz)], codes)
    c, v = FR.outcomes(ds)
    row = FR.cell_row(rep.Row, "cell", "chaotic", (iy, iz), (0.239, 0.238), c, v, [R.CHAOTIC], "s")
    assert row.verdict == "agrees" and "at the nearest cell (0.240, 0.240)" in row.helijax and "M = 16" in row.helijax
    reg = FR.region_row(rep.Row, "map", "p", c, v, FR.PAPER_REGIMES, "s")
    assert reg.verdict == "differs" and "M = 144 over 9 points" in reg.helijax
    # Control: k x t_on x member with known equilibria; the E3 row counts the one equilibrium at k = 18 that is E3.
    E3 = np.array([-62.84, -0.05, -0.30, 0.03, 6.30])
    states = {"k7_S0": [1.0, 0, 0, 0, 0], "k18_S0": [62.6, 0.05, -0.3, -0.03, -6.28], "k18_S1": E3.tolist()}
    eq = np.full((2, 4, 8), -1)
    i, j = np.meshgrid(np.arange(4), np.arange(8), indexing="ij")
    eq[1] = np.where((i + j) % 4 != 0, 2, 1)  # E3 (k18_S1) in 24 of 32 runs, 3 of 4 of every member's
    reg = np.full((2, 4, 8), int(R.SINK))
    reg[0, :, :2] = R.PERIODIC  # periodic: 8 of 32 runs, but the same 2 members at every switch-on time
    cp = member_ds([("k", [7.0, 18.0]), ("t_on", np.linspace(200, 210, 4))], reg,
                   {"equilibrium": (("k", "t_on", "member"), eq.astype(np.int8),
                                    {"flag_values": [-1, 0, 1, 2], "flag_meanings": "none k7_S0 k18_S0 k18_S1"})})
    cp.attrs["equilibrium_states_json"] = json.dumps(states)
    cp.attrs["config_json"] = json.dumps({**json.loads(cp.attrs["config_json"]), "axes": {
        "k": [7.0, 18.0], "t_on": list(np.linspace(200, 210, 4))}, "axis_order": ["k", "t_on"], "dt": 1e-3,
        "t_transient": 400.0, "t_measure": 200.0, "n_blocks": 20, "backend": "native"})
    rows, text = rep.control_fraction_rows(cp, E3)
    k7, k18 = rows
    # Clustered: the 8 runs are 2 members' -> Wilson at the effective size 8: [0.07, 0.59], not [0.13, 0.42].
    assert k7.verdict == "mixed" and "p 0.25 [0.07, 0.59], M = 32, effective 8 over 4 switch-on times" in k7.helijax
    # Spread over the members (no member effect): 32 independent runs.
    assert k18.verdict == "agrees" and "p 0.75 [0.58, 0.87], M = 32 over" in k18.helijax
    assert "native" in k18.settings and "8 members" in k18.settings
    assert text[1] == "k = 18 (M = 32): k18_S0 0.25 [0.13, 0.42], k18_S1 0.75 [0.58, 0.87]"
    spread = np.zeros((4, 8), bool)
    spread[i % 4 == j % 4] = True  # 8 of 32 again, two per member
    assert FR.control_row(rep.Row, "c", "p", spread, np.ones_like(spread), "s").verdict == "differs"


@pytest.mark.slow  # two backends' ensembles, 45-65 s
def test_native_and_xla_give_the_same_ensemble_verdicts_at_small_scale(tmp_path):
    # The quick reproduction's comparison is benchmarks/backend_verdicts.py; this is its smoke-scale twin.
    specs = {s: rep.shorten(load_sweep_script(str(SWEEPS / s))(rep.SMOKE_RESOLUTION[s])) for s in ENSEMBLE_SCRIPTS}
    verdicts = {}
    for backend in ("native", "xla"):
        paths = {}
        for script, spec in specs.items():
            out = str(tmp_path / f"{backend}_{script[:-3]}.h5")
            assert hj.run_spec(dataclasses.replace(spec, backend=backend), out, progress=False)["complete"]
            paths[script[:-3]] = out
        rows = rep.ensemble_rows(paths)
        assert all(f", {backend}" in r.settings for r in rows)
        verdicts[backend] = [(r.claim, r.verdict) for r in rows]
    assert len(verdicts["native"]) == 2 + 2 + 5 + 2  # at smoke resolution no 6b grid point is in (0.22, 0.236]
    assert verdicts["native"] == verdicts["xla"]


def test_attractor_counts_for_the_sections():
    ds = xr.Dataset({"n_attractors": (("I_z",), np.array([1, 2, 2, -1], np.int16))})
    assert FR.attractor_text(ds).endswith(": 1 at 1 point, 2 at 2 points")
    assert FR.attractor_text(xr.Dataset()) == ""


def test_fig6d_point_rows_judge_each_point_by_its_members():
    from helijax._paper import FIG6D

    ys = sorted({p[0] for p, *_ in FIG6D.values()})
    zs = sorted({p[1] for p, *_ in FIG6D.values()})
    M = 32
    codes = np.full((4, 4, M), int(R.PERIODIC))
    lam = np.zeros((4, 4, M, 3))
    rng = np.random.default_rng(0)
    (cy, cz), *_ = FIG6D["d1"]  # claimed chaotic, L1 = 0.19, L2 = 0
    i, j = ys.index(cy), zs.index(cz)
    codes[i, j, :24] = R.CHAOTIC  # 24 of 32 chaotic: p 0.75 [0.58, 0.87] -> agrees
    lam[i, j, :24, 0] = 0.19 + 0.05 * rng.standard_normal(24)  # around the printed L1
    lam[i, j, :24, 1] = 0.002 * rng.standard_normal(24)
    lam[i, j, :24, 2] = -0.6
    cfg = {"ensemble": {"n": M, "scale": 1e-3, "seed": 0, "around": None, "lo": None}, "y0": [0.0] * 5,
           "axes": {"I_y": ys, "I_z": zs}, "axis_order": ["I_y", "I_z"], "dt": 2e-3, "t_transient": 500.0,
           "t_measure": 500.0, "n_blocks": 20}
    ds = xr.Dataset({"settled_regime": (("I_y", "I_z", "member"), codes.astype(np.int8)),
                     "lyapunov_settled": (("I_y", "I_z", "member", "exponent"), lam)},
                    coords={"I_y": ys, "I_z": zs}, attrs={"config_json": json.dumps(cfg)})
    rows = rep.point_fraction_rows(ds)
    assert len(rows) == 3 * len(FIG6D)
    chaotic = [r for r in rows if r.claim.startswith(f"Fig. 6d point ({cy}, {cz})")]
    assert chaotic[0].verdict == "agrees" and "p 0.75" in chaotic[0].helijax
    assert chaotic[1].verdict == "agrees" and chaotic[2].verdict == "agrees"  # L1 ~ 0.19, L2 ~ 0
    # A point whose members all end elsewhere: the regime differs, its exponents cannot be compared.
    (qy, qz), *_ = FIG6D["d2"]  # claimed quasi-periodic; every member here is periodic
    qp = [r for r in rows if r.claim.startswith(f"Fig. 6d point ({qy}, {qz})")]
    assert qp[0].verdict == "differs" and all(r.verdict == "unresolved" for r in qp[1:])


def test_printed_exponent_is_judged_per_attractor_not_by_the_pool():
    # Issue 10: two chaotic attractors, L1 0.32 and 0.52, each with a small run-to-run scatter. A printed 0.19
    # is one finite run on neither. Their pool (mean ~0.4, scatter ~0.1 from the mixture) would have put it
    # within 2 s.e., and the pool's mean moves with the shares the arithmetic picks.
    def runs(m, s, n):  # n values with mean m and sample s.d. s exactly (one value: m)
        if n == 1:
            return np.array([m])
        u = np.linspace(-1.0, 1.0, n)
        return m + s * (u - u.mean()) / u.std(ddof=1)

    for n_a, n_b in ((12, 7), (18, 1), (12, 15)):
        lam = np.concatenate([runs(0.32, 0.02, n_a), runs(0.52, 0.015, n_b)])
        ids = np.array([10] * n_a + [11] * n_b)
        row = rep.attractor_value_row("L1", 0.19, lam, ids, "chaotic", "s")
        assert row.verdict == "differs", (n_a, n_b, row)           # 6.5 run s.d. below A, further below B
        assert rep.attractor_value_row("L1", 0.33, lam, ids, "chaotic", "s").verdict == "agrees"   # 0.5 s.d.
        # Between the two attractors: the pool would agree, no attractor does.
        assert rep.attractor_value_row("L1", 0.42, lam, ids, "chaotic", "s").verdict == "differs"
        # 2.5 run s.d. from A: inside the middle 95 % of its runs or not, 12 or 18 runs cannot tell.
        assert rep.attractor_value_row("L1", 0.27, lam, ids, "chaotic", "s").verdict == "mixed"
    # One member per attractor gives no scatter to compare with.
    row = rep.attractor_value_row("L1", 0.3, np.array([0.3, 0.5, np.nan]), np.array([1, 2, 3]), "chaotic", "s")
    assert row.verdict == "unresolved"
    # Three runs at 0.30 +- 0.02 know little of their tails: 3.5 and 7.5 s.d. out are mixed, 15 s.d. differs.
    lam3, one = np.array([0.28, 0.30, 0.32]), np.zeros(3, int)
    assert [rep.attractor_value_row("L1", v, lam3, one, "chaotic", "s").verdict for v in (0.31, 0.37, 0.45, 0.60)] \
        == ["agrees", "mixed", "mixed", "differs"]


def test_tolerance_factors_match_the_tables():
    # Two-sided normal tolerance factors, 95 % content, 95 % confidence (NIST/SEMATECH e-Handbook 7.2.6.3;
    # Howe's approximation, within 0.5 % of the exact factors): n = 10, 20, 100 -> 3.379, 2.752, 2.233.
    for n, k in ((10, 3.379), (20, 2.752), (100, 2.233)):
        assert abs(rep.tolerance_factors(n)[0] - k) < 0.005 * k
    # The inner factor is below z = 1.96 and rises to it as n grows; the outer one falls to it.
    inner = [rep.tolerance_factors(n)[1] for n in (5, 20, 1000)]
    assert inner == sorted(inner) and inner[-1] < 1.96 < rep.tolerance_factors(1000)[0] < 2.1
