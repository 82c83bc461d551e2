"""Figures: plot_file on every kind of file, legends, colour bars, orientation, no leaks."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

mpl = pytest.importorskip("matplotlib")
mpl.use("Agg")
import matplotlib.legend  # noqa: E402,F401
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

import helijax as hj  # noqa: E402
from helijax import _store, plot  # noqa: E402
from helijax._store import Axis, SweepStore, Variable  # noqa: E402

REGIMES = "sink periodic quasi_periodic chaotic unbounded diverged undetermined"
STATES = ["omega_x", "omega_y", "omega_z", "a", "b"]
E1 = [-0.9401, 1.1036, -29.5451, -0.0892, 0.0584]
E2 = [63.0, -0.5, 1.0, 0.2, 6.4]


def synthetic_sweep(path, axes, regime, lyapunov=None, equilibrium=None, equilibrium_names=("E1", "E2"),
                    states=None, attrs=None):
    """A sweep file written through SweepStore, with the given per-point regime (and equilibrium) codes."""
    shape = tuple(len(v) for _, v, _ in axes)
    regime = np.asarray(regime, np.int8).reshape(shape)
    lam = (np.asarray(lyapunov, float) if lyapunov is not None
           else np.where(regime[..., None] == 3, 0.5, -0.7) + np.array([0.0, -0.4]))
    store_axes = [Axis(n, np.asarray(v, float), u, f"initial {n}" if n in STATES else f"parameter {n}")
                  for n, v, u in axes]
    variables = [
        Variable("lyapunov", "float64", (("exponent", 2),), "1/s", "Lyapunov exponents"),
        Variable("lyapunov_stderr", "float64", (("exponent", 2),), "1/s", "standard error"),
        Variable("regime", "int8", (), "1", "dynamical regime",
                 {"flag_values": list(range(7)), "flag_meanings": REGIMES}, -1),
    ]
    lam = np.where(regime[..., None] < 0, np.nan, lam)  # as a sweep leaves unwritten points
    data = {"lyapunov": lam, "lyapunov_stderr": np.full(lam.shape, 0.05), "regime": regime}
    if equilibrium is not None:
        variables.append(Variable("equilibrium", "int8", (), "1", "known equilibrium the orbit converged to", {
            "flag_values": [-1, *range(len(equilibrium_names))],
            "flag_meanings": " ".join(["none", *equilibrium_names])}, -1))
        data["equilibrium"] = np.asarray(equilibrium, np.int8).reshape(shape)
    n = int(np.prod(shape))
    all_attrs = {"sweep_name": "synthetic", "description": "test"}
    if states is not None:
        all_attrs["equilibrium_states_json"] = json.dumps(states)
    all_attrs.update(attrs or {})
    with SweepStore.create(path, axes=store_axes, variables=variables,
                           extra_coords={"exponent": (np.arange(1, 3), "1", "exponent index")},
                           tile_size=n, config={"t": 1}, config_text="", attrs=all_attrs) as st:
        # Unwritten points keep their fill (regime -1, NaN): mask with -1 in ``regime``.
        st.write_tile(0, {k: v.reshape(n, *v.shape[len(shape):]) for k, v in data.items()})
    return path


def basin_file(path):
    ox, oy = np.linspace(-60, 60, 41), np.linspace(-40, 40, 31)
    X, Y = np.meshgrid(ox, oy, indexing="ij")
    r = np.hypot(X, Y)
    regime = np.full(X.shape, 0)
    equilibrium = np.full(X.shape, -1)
    equilibrium[r < 30] = 0                                  # basin of E1 (a sink)
    regime[(r >= 30) & (X > 0)] = 3                        # chaotic
    sel = (r >= 30) & (X <= 0)
    regime[sel] = 1 + (np.arange(sel.sum()) % 6)           # every other regime
    equilibrium[(X > 45) & (Y < -30)] = 1                    # a corner converging to E2
    regime[(X > 45) & (Y < -30)] = 0
    regime[:2, :2] = -1                                    # not computed
    return synthetic_sweep(path, [("omega_x", ox, "rad/s"), ("omega_y", oy, "rad/s")], regime,
                           equilibrium=equilibrium, states={"E1": E1, "E2": E2})


def runs_file(path):
    t = np.linspace(0.0, 60.0, 6001)
    sink = np.stack([-0.94 * (1 - np.exp(-t / 3)), 1.1 * (1 - np.exp(-t / 3)), -29.5 * (1 - np.exp(-t / 5)),
                     -0.09 + 0.01 * np.sin(t), 0.06 + 0.01 * np.cos(t)], -1)
    chaos = np.stack([40 * np.sin(1.3 * t) * np.cos(0.31 * t), 30 * np.cos(0.9 * t), 20 * np.sin(0.5 * t + 1),
                      2 * np.sin(2 * t), 6 + np.cos(3 * t)], -1)
    chaos[5000:] = np.nan  # stopped early
    _store.write_runs(path, runs=["sink E1", "chaos/E2"], time=t, components=STATES,
                      units={c: ("rad/s" if c.startswith("omega") else "rad") for c in STATES},
                      data=np.stack([sink, chaos]), lyapunov=np.array([[-1.23, -2.0], [1.109, 0.0]]),
                      lyapunov_stderr=np.array([[0.01, 0.02], [0.03, 0.01]]),
                      run_vars={"t_on": (np.array([0.0, 20.0]), "s", "control switch-on time"),
                                "regime": (np.array([0, 3], np.int8), "1", "regime")},
                      config={"runs": 2}, config_text="", attrs={"sweep_name": "fig3", "regime_meanings": REGIMES})
    return path


@pytest.fixture(scope="module")
def real_sweeps(tmp_path_factory):
    d = tmp_path_factory.mktemp("real")
    two = hj.SweepSpec("real2d", axes=(hj.Axis.linspace("I_y", 0.2, 0.4, 6), hj.Axis.linspace("I_z", 0.2, 0.4, 5)),
                       params={"I_x": 0.29}, k=2, t_transient=10.0, t_measure=20.0)
    one = hj.SweepSpec("real1d", axes=(hj.Axis.linspace("I_z", 0.2, 0.3, 8),), params={"I_x": 0.29, "I_y": 0.233},
                       k=2, t_transient=10.0, t_measure=20.0)
    hj.run_sweep(two, str(d / "s2.h5"), progress=False)
    hj.run_sweep(one, str(d / "s1.h5"), progress=False)
    return d / "s2.h5", d / "s1.h5"


def check_png(path):
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n", path
    assert os.path.getsize(path) > 10_000, path
    img = mpimg.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) > 200
    assert np.ptp(img[..., :3].reshape(-1, 3), axis=0).max() > 0.5, f"{path} is (nearly) one colour"


def names(paths):
    return sorted(os.path.basename(p) for p in paths)


def test_plot_file_writes_every_figure(tmp_path, real_sweeps):
    s2, s1 = real_sweeps
    before = plt.get_fignums()
    out = tmp_path / "figs"
    got = {
        "s2": plot.plot_file(s2, out),
        "s1": plot.plot_file(s1, out),
        "basin": plot.plot_file(basin_file(tmp_path / "basin.h5")),
        "runs": plot.plot_file(runs_file(tmp_path / "runs.h5"), out),
    }
    assert names(got["s2"]) == ["s2_lyapunov_map.png", "s2_regime_map.png"]
    assert names(got["s1"]) == ["s1_regime_map.png", "s1_spectrum.png"]
    assert names(got["basin"]) == ["basin_basin_map.png", "basin_lyapunov_map.png", "basin_regime_map.png"]
    assert all(os.path.dirname(p) == str(tmp_path) for p in got["basin"])  # default: beside the file
    assert names(got["runs"]) == ["runs_phase_portrait_chaos_E2.png", "runs_phase_portrait_sink_E1.png",
                                  "runs_timeseries_chaos_E2.png", "runs_timeseries_sink_E1.png"]
    for paths in got.values():
        for p in paths:
            check_png(p)
    assert plt.get_fignums() == before  # every figure closed


def legend_texts(fig):
    """Texts of every legend: each axes' own, extra ones added as artists, the figure's."""
    legends = []
    for ax in fig.axes:
        legends += [c for c in ax.get_children() if isinstance(c, mpl.legend.Legend) and c not in legends]
    legends += list(fig.legends)
    return [t.get_text() for leg in legends for t in leg.get_texts()]


def test_regime_legend_lists_only_present_regimes(tmp_path):
    iy, iz = np.linspace(0.2, 0.3, 4), np.linspace(0.1, 0.2, 3)
    regime = np.array([[0, 0, 3], [0, 3, 3], [0, 0, 0], [3, 3, 0]])
    ds = hj.load(synthetic_sweep(tmp_path / "two.h5", [("I_y", iy, "kg m^2"), ("I_z", iz, "kg m^2")], regime))
    fig = plot.regime_map(ds)
    assert legend_texts(fig) == ["sink", "chaotic"]
    assert "kg m^2" in fig.axes[0].get_xlabel() and "kg m^2" in fig.axes[0].get_ylabel()
    plt.close(fig)
    regime[0, 0] = -1
    partial = hj.load(synthetic_sweep(tmp_path / "p.h5", [("I_y", iy, "kg m^2"), ("I_z", iz, "kg m^2")], regime))
    fig = plot.regime_map(partial)
    assert legend_texts(fig) == ["sink", "chaotic", "not computed"]
    assert "computed" in fig.axes[0].get_title()
    plt.close(fig)


def test_lyapunov_map_colorbar_and_units(tmp_path):
    iy, iz = np.linspace(0.2, 0.3, 5), np.linspace(0.1, 0.2, 4)
    regime = np.where(np.arange(20).reshape(5, 4) % 4 == 0, 3, 0)
    lam = np.stack([np.linspace(-1, 0.3, 20).reshape(5, 4), np.full((5, 4), -1.0)], -1)
    lam[1, 1] = np.nan
    ds = hj.load(synthetic_sweep(tmp_path / "l.h5", [("I_y", iy, "kg m^2"), ("I_z", iz, "kg m^2")], regime, lam))
    fig = plot.lyapunov_map(ds)
    ax = fig.axes[0]
    cbars = [a for a in fig.axes if a is not ax]
    assert len(cbars) == 1 and "1/s" in cbars[0].get_ylabel() and "L1" in cbars[0].get_ylabel()
    assert "kg m^2" in ax.get_xlabel() and "I_y" in ax.get_xlabel() and "I_z" in ax.get_ylabel()
    assert "regime boundary" in legend_texts(fig) and any("not computed" in t for t in legend_texts(fig))
    assert ax.get_title()
    plt.close(fig)
    fig = plot.lyapunov_map(ds, exponent=2)  # all negative: a norm centred at 0 must still work
    assert "L2" in fig.axes[1].get_ylabel()
    plt.close(fig)
    with pytest.raises(ValueError, match="exponent 3"):
        plot.lyapunov_map(ds, exponent=3)


def test_first_axis_is_horizontal(tmp_path):
    """Data varying only along the first axis must vary along x of the image, not y."""
    iy, iz = np.linspace(0.2, 0.3, 6), np.linspace(0.1, 0.2, 4)
    regime = np.repeat(np.array([0, 0, 0, 3, 3, 3])[:, None], 4, axis=1)
    lam = np.stack([np.repeat(np.linspace(-1, 1, 6)[:, None], 4, axis=1), np.full((6, 4), -1.0)], -1)
    ds = hj.load(synthetic_sweep(tmp_path / "o.h5", [("I_y", iy, "kg m^2"), ("I_z", iz, "kg m^2")], regime, lam))
    for make in (plot.regime_map, plot.lyapunov_map):
        fig = make(ds)
        ax = fig.axes[0]
        assert "I_y" in ax.get_xlabel() and "I_z" in ax.get_ylabel()
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
        (x0, y0), (x1, y1) = ax.transData.transform([(0.205, 0.105), (0.295, 0.195)])
        h = img.shape[0]
        row = lambda y, x: img[int(h - y), int(x)]  # noqa: E731 (display y is from the bottom)
        left_bottom, left_top = row(y0, x0), row(y1, x0)
        right_bottom = row(y0, x1)
        assert np.abs(left_bottom - left_top).max() < 10, make.__name__  # constant along y
        assert np.abs(left_bottom - right_bottom).sum() > 150, make.__name__  # changes along x
        assert left_bottom[2] > left_bottom[0] and right_bottom[0] > right_bottom[2]  # blue -> red
        plt.close(fig)


def test_basin_categories_and_stars(tmp_path):
    ds = hj.load(basin_file(tmp_path / "b.h5"))
    fig = plot.basin_map(ds)
    texts = legend_texts(fig)
    assert texts[:3] == ["basin of E1", "basin of E2", "chaotic attractor"]
    assert {"other attractor", "unbounded", "diverged/undetermined", "not computed", "known equilibrium"} <= set(texts)
    stars = [ln for ln in fig.axes[0].lines if ln.get_marker() == "*"]
    assert len(stars) == 1  # E1 lies in the window; E2 (omega_x = 63) does not
    np.testing.assert_allclose(stars[0].get_xydata(), [[E1[0], E1[1]]])
    assert "rad/s" in fig.axes[0].get_xlabel() and "omega" in fig.axes[0].get_ylabel()
    plt.close(fig)
    # Without an equilibrium variable: the regime categories.
    plain = ds.drop_vars("equilibrium")
    fig = plot.basin_map(plain)
    assert "chaotic" in legend_texts(fig) and "basin of E1" not in legend_texts(fig)
    plt.close(fig)


def test_one_dimensional_and_plain_xarray(tmp_path):
    x = np.linspace(0.2, 0.3, 9)
    regime = np.array([0, 0, 1, 2, 3, 3, -1, 4, 5])
    path = synthetic_sweep(tmp_path / "one.h5", [("I_z", x, "kg m^2")], regime)
    xr = pytest.importorskip("xarray")
    for ds in (hj.load(path), xr.open_dataset(path, engine="h5netcdf")):  # plain CF decoding: NaN fills
        fig = plot.spectrum_plot(ds)
        assert {"L1 ± 1 s.e.", "L2 ± 1 s.e."} <= set(legend_texts(fig))
        assert {"sink", "periodic", "quasi-periodic", "chaotic", "not computed"} <= set(legend_texts(fig))
        assert "kg m^2" in fig.axes[-1].get_xlabel() and "1/s" in fig.axes[0].get_ylabel()
        plt.close(fig)
        fig = plot.regime_map(ds)
        assert legend_texts(fig)[:-1] == ["sink", "periodic", "quasi-periodic", "chaotic", "unbounded", "diverged",
                                     "not computed"]
        plt.close(fig)
        ds.close()
    with pytest.raises(ValueError, match="2-D sweep"):
        plot.lyapunov_map(hj.load(path))


def test_runs_figures(tmp_path):
    ds = hj.load(runs_file(tmp_path / "r.h5"))
    fig = plot.timeseries_plot(ds, "chaos/E2", t_range=(10, 55))
    axs = fig.axes
    assert len(axs) == 5 and axs[0].get_ylabel() == r"$\omega_x$ (rad/s)" and axs[3].get_ylabel() == "$a$ (rad)"
    assert "chaos/E2" in fig._suptitle.get_text() and "L1 = 1.109 ± 0.03 1/s" in fig._suptitle.get_text()
    assert "regime: chaotic" in fig._suptitle.get_text()
    assert axs[-1].get_xlabel() == "time (s)" and "control switch-on time = 20 s" in legend_texts(fig)
    plt.close(fig)
    fig = plot.timeseries_plot(ds, "sink E1", components=["omega_z"])
    assert len(fig.axes) == 1 and legend_texts(fig) == []  # t_on = 0 s, the start: not marked
    assert "regime: sink" in fig._suptitle.get_text()
    plt.close(fig)
    fig = plot.phase_portrait(ds, "sink E1")
    ax = fig.axes[0]
    assert "rad/s" in ax.get_xlabel() and "rad/s" in ax.get_zlabel() and "sink E1" in ax.get_title()
    plt.close(fig)
    fig = plot.phase_portrait(ds, "sink E1", components=("a", "b"))
    assert fig.axes[0].get_xlabel() == "$a$ (rad)"
    plt.close(fig)
    with pytest.raises(ValueError, match="no run"):
        plot.timeseries_plot(ds, "nope")
    with pytest.raises(ValueError, match="holds no samples"):
        plot.timeseries_plot(ds, "sink E1", t_range=(100, 200))


def test_decimate_keeps_envelope():
    t = np.linspace(0, 1, 100_001)
    y = np.sin(200 * t)
    y[50_000:50_010] = np.nan
    td, yd = plot._decimate(t, y, 2000)
    assert td.size <= 2100 and np.all(np.diff(td) >= 0)
    assert np.nanmax(yd) > 0.999 and np.nanmin(yd) < -0.999


def test_import_helijax_does_not_import_matplotlib():
    code = "import helijax, sys; assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


def test_into_callers_axes_and_three_axes(tmp_path):
    x = np.linspace(0.2, 0.3, 7)
    ds = hj.load(synthetic_sweep(tmp_path / "one.h5", [("I_z", x, "kg m^2")], [0, 0, 3, 3, 1, -1, 0]))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    assert plot.spectrum_plot(ds, ax=a1) is fig and plot.regime_map(ds, ax=a2) is fig
    texts = legend_texts(fig)
    assert {"L1 ± 1 s.e.", "sink", "chaotic", "periodic", "not computed"} <= set(texts)
    fig.savefig(tmp_path / "both.png", dpi=60)
    plt.close(fig)
    three = synthetic_sweep(tmp_path / "three.h5", [("I_x", [0.1, 0.2, 0.3], "kg m^2"), ("I_y", [0.2, 0.3], "kg m^2"),
                                                    ("I_z", [0.1, 0.2, 0.3, 0.4], "kg m^2")], np.zeros(24))
    assert names(plot.plot_file(three)) == ["three_lyapunov_map_I_z2.png", "three_regime_map_I_z2.png"]
    with pytest.raises(ValueError, match=r"isel\(I_z=0\)"):
        plot.regime_map(hj.load(three))


# --- ensembles: fractions with Wilson bounds, maps of the chaotic share and of n_attractors ---------


def ensemble_dataset(axes, counts, members=16, fraction_var=True):
    """An xarray ensemble sweep: per point ``counts`` = {regime code: members}, the rest sink; per-member
    ``regime`` (*axes, member) and, with ``fraction_var``, ``regime_fraction`` over a named category axis."""
    import xarray as xr

    from helijax._analysis.stats import fractions

    shape = tuple(len(v) for _, v in axes)
    reg = np.zeros((*shape, members), np.int8)
    for idx in np.ndindex(shape):
        k = 0
        for code, n in counts(idx).items():
            reg[idx][k:k + n] = code
            k += n
    dims = [n for n, _ in axes]
    ds = xr.Dataset({"regime": ((*dims, "member"), reg, {"flag_values": list(range(9)),
                                                          "flag_meanings": REGIMES + " transient intermittent"})},
                    coords={**{n: (n, np.asarray(v, float), {"units": "kg m^2"}) for n, v in axes},
                            "member": np.arange(members)}, attrs={"sweep_name": "ens"})
    if fraction_var:
        valid = reg != 5
        f, lo, hi, _ = fractions(np.where(valid, reg, 0), 9, axis=-1, valid=valid)
        names = (REGIMES + " transient intermittent").split()
        for name, v in (("regime_fraction", f), ("regime_fraction_low", lo), ("regime_fraction_high", hi)):
            ds[name] = ((*dims, "regime_class"), v)
        ds = ds.assign_coords(regime_name=("regime_class", names))
    return ds


def test_fraction_plot_stacks_the_shares_and_draws_wilson_bands():
    x = np.linspace(0.22, 0.25, 5)
    # chaotic 16, 12, 8, 4, 0 of 16; at the second point 4 more members diverged (left out).
    ds = ensemble_dataset([("I_z", x)], lambda i: {3: 16 - 4 * i[0]} if i[0] != 1 else {3: 12, 5: 4})
    for d in (ds, ds.drop_vars(["regime_fraction", "regime_fraction_low", "regime_fraction_high"])):
        fig = plot.fraction_plot(d)
        try:
            top, bottom = fig.axes[:2]
            polys = [c for c in top.collections if c.get_paths()]
            assert len(polys) == 2  # chaotic and sink: the regimes present
            # The stack's upper edge is 1 everywhere: the shares of the counted members sum to one.
            ymax = max(p.get_paths()[0].vertices[:, 1].max() for p in polys)
            assert ymax == pytest.approx(1.0)
            lines = {tuple(np.round(ln.get_ydata(), 6)) for ln in bottom.lines if len(ln.get_ydata()) == 5}
            assert (1.0, 1.0, 0.5, 0.25, 0.0) in lines  # 12 of 12 counted members chaotic at the second point
            bands = [c for c in bottom.collections if c.get_paths()]
            from helijax._analysis.stats import wilson

            lo, hi = wilson(8, 16)
            ys = np.concatenate([b.get_paths()[0].vertices for b in bands])
            at = ys[np.isclose(ys[:, 0], x[2])][:, 1]
            assert np.any(np.isclose(at, lo)) and np.any(np.isclose(at, hi))
        finally:
            plt.close(fig)


def test_fraction_map_marks_the_cells_whose_interval_holds_one_half():
    iy, iz = np.linspace(0.2, 0.3, 4), np.linspace(0.2, 0.3, 3)
    chaotic = np.array([[16, 8, 0], [12, 9, 7], [1, 16, 15], [0, 0, 3]])
    ds = ensemble_dataset([("I_y", iy), ("I_z", iz)], lambda i: {3: int(chaotic[i])})
    fig = plot.fraction_map(ds)
    try:
        mesh = fig.axes[0].collections[0]
        assert np.allclose(np.asarray(mesh.get_array()).reshape(3, 4), (chaotic / 16).T)
        from helijax._analysis.stats import wilson

        lo, hi = wilson(chaotic, 16)
        dots = [ln for ln in fig.axes[0].lines if ln.get_marker() == "o"][0]
        assert len(dots.get_xdata()) == int(np.sum((lo <= 0.5) & (hi >= 0.5))) == 3  # 8, 9, 7 of 16 (12 of 16: [0.505, 0.898])
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="no regime 'torus'"):
        plot.fraction_map(ds, "torus")


def test_n_attractors_map_and_the_ensemble_jobs():
    iy, iz = np.linspace(0.2, 0.3, 3), np.linspace(0.2, 0.3, 2)
    ds = ensemble_dataset([("I_y", iy), ("I_z", iz)], lambda i: {3: 8})
    ds["n_attractors"] = (("I_y", "I_z"), np.array([[1, 2], [3, 1], [-1, 2]], np.int16))
    fig = plot.n_attractors_map(ds)
    try:
        cb = fig.axes[1]
        assert [t for t in cb.get_yticks()] == [0, 1, 2, 3]
        arr = np.ma.asarray(fig.axes[0].collections[0].get_array()).reshape(2, 3)  # (I_z, I_y)
        assert arr.mask[0, 2] and not arr.mask.ravel()[[0, 1, 3, 4, 5]].any()  # -1 at (0.3, 0.2): not computed
    finally:
        plt.close(fig)
    names = [s for s, _ in plot._jobs(ds)]
    assert names == ["chaotic_fraction_map", "n_attractors_map", "regime_map_member0"]
    one = ensemble_dataset([("I_z", iy)], lambda i: {3: 8})
    assert [s for s, _ in plot._jobs(one)] == ["fractions"]
    with pytest.raises(ValueError, match="needs a 1-D sweep"):
        plot.fraction_plot(ds)


def test_plot_file_on_real_ensemble_sweeps(tmp_path):
    ens = hj.Ensemble(n=3, scale=1e-3, seed=0)
    one = hj.SweepSpec("e1", axes=(hj.Axis.linspace("I_z", 0.22, 0.25, 3),), params={"I_x": 0.29, "I_y": 0.233},
                       ensemble=ens, k=2, t_transient=1.0, t_measure=2.0)
    two = hj.SweepSpec("e2", axes=(hj.Axis.linspace("I_y", 0.2, 0.3, 2), hj.Axis.linspace("I_z", 0.2, 0.3, 2)),
                       params={"I_x": 0.29}, ensemble=ens, k=2, t_transient=1.0, t_measure=2.0)
    for spec, want in ((one, {"e1_fractions.png", "e1_spectrum_member0.png"}),
                       (two, {"e2_chaotic_fraction_map.png", "e2_regime_map_member0.png"})):
        path = str(tmp_path / f"{spec.name}.h5")
        hj.run_sweep(spec, path, progress=False)
        written = plot.plot_file(path, tmp_path / "figs")
        assert {os.path.basename(w) for w in written} >= want
        assert all(os.path.getsize(w) > 10_000 for w in written)


def test_outcomes_against_a_few_uneven_cases_are_points_with_intervals():
    """The control's gains k = 4, 7, 22: shares per gain pooled over t_on, not a plane with meaningless cell widths."""
    import xarray as xr

    from helijax.plot.ensembles import is_case_axis, outcome_points
    from helijax.plot.files import _jobs

    k, t_on, m = [4.0, 7.0, 22.0], [200.0, 205.0], 4
    R = hj.Regime
    reg = np.full((3, 2, m), int(R.SINK), np.int8)
    reg[0, :, :3] = R.PERIODIC            # k = 4: 3 of 4 members periodic at both t_on
    eq = np.where(reg == R.SINK, 0, -1).astype(np.int8)
    eq[2, :, :2] = 1                      # k = 22: half reach the second equilibrium
    ds = xr.Dataset({"regime": (("k", "t_on", "member"), reg, {**R.flag_attrs()}),
                     "settled_regime": (("k", "t_on", "member"), reg, {**R.flag_attrs()}),
                     "equilibrium": (("k", "t_on", "member"), eq,
                                     {"flag_values": [-1, 0, 1], "flag_meanings": "none E_a E_b"})},
                    coords={"k": k, "t_on": t_on, "member": np.arange(m)})
    assert is_case_axis(k) and not is_case_axis(t_on) and not is_case_axis(np.linspace(0, 1, 20))
    fig = outcome_points(ds, "k")
    series = {c.get_label(): c for c in fig.axes[0].containers}
    assert set(series) == {"at E_a", "at E_b", "periodic"}
    y = lambda label: series[label].lines[0].get_ydata()  # noqa: E731
    np.testing.assert_allclose(y("at E_a"), [0.25, 1.0, 0.5])   # a recurring outcome: at every gain
    np.testing.assert_allclose(y("periodic"), [0.75])           # seen at one gain only: drawn there alone
    np.testing.assert_allclose(y("at E_b"), [0.5])
    names = [n for n, _ in _jobs(ds.assign_attrs(sweep_name="c"))]
    assert any(n.startswith("outcomes_vs_k") for n in names) and not any("chaotic_fraction_map" in n for n in names)
    # A regime in its colour of every map; no equilibrium in a regime's colour (the sink's blue was S0's).
    from matplotlib.colors import to_hex

    from helijax.plot._style import REGIME_COLOURS

    colour = lambda label: to_hex(series[label].lines[0].get_color())  # noqa: E731
    assert colour("periodic") == REGIME_COLOURS["periodic"]
    assert {colour("at E_a"), colour("at E_b")}.isdisjoint(REGIME_COLOURS.values())
    assert "over 4 members" in fig.axes[0].get_title()
    # A file sampled sequentially says how many of the budget its cells ran, not the budget.
    used = np.full((3, 2), 2, np.int16)
    used[1, 0] = 4
    seq = outcome_points(ds.assign(members_used=(("k", "t_on"), used)), "k")
    assert "over 2-4 of 4 members (sequential)" in seq.axes[0].get_title()


# Tier 2: a child process started (13 s with its imports); the smoke reproduction of tests/test_wheel.py runs it
# too, and tier 1 covers plot_file itself.
@pytest.mark.slow
def test_report_figures_drawn_by_a_second_process_are_those_drawn_in_process(tmp_path):
    from types import SimpleNamespace

    from helijax._report.analyse import _Figures

    runs, basin = str(runs_file(tmp_path / "runs.h5")), str(basin_file(tmp_path / "basin.h5"))
    broken = tmp_path / "broken.h5"
    broken.write_text("not an HDF5 file")
    ctx = SimpleNamespace(out=tmp_path, figs=tmp_path / "figs")
    ctx.figs.mkdir()
    figures = _Figures(ctx, {"fig3_modes": runs, "fig4_basin": basin, "fig5_onset": str(broken)})
    assert figures.proc is not None  # drawn ahead, in a child
    got = figures.get(runs) + figures.get(basin)
    with pytest.raises(Exception):  # the child's error line: redrawn here, where the error surfaces
        figures.get(str(broken))
    figures.close()
    assert figures.proc is None
    here = plot.plot_file(runs, tmp_path / "here") + plot.plot_file(basin, tmp_path / "here")
    assert [os.path.basename(p) for p in got] == [os.path.basename(p) for p in here] and len(got) == 7
    for p in got:
        check_png(tmp_path / p)
