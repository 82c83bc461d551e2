"""The reproduction's jobs: which sweep script at which resolution, and their expected cost.
"""

from __future__ import annotations


import dataclasses
from pathlib import Path
from typing import Any

from .._errors import SweepError
from .._paper import FIG6D_POINTS
from .._sweep.scripts import load_sweep_script
from .ensembles import window_pools
from .tables import Row

#: Per-figure jobs: sweep script, resolution in quick mode (None: the script's default = full).
JOBS: tuple[tuple[str, int | None], ...] = (
    ("fig3_modes.py", 20001),
    ("fig4_basin.py", 24),
    ("fig4b_trajectories.py", 10001),
    ("fig5_onset.py", 40001),
    ("fig6a_Iz.py", 40),
    ("fig6b_Iy.py", 40),
    ("fig6c_inertia_map.py", 20),
    ("fig6d_points.py", 20001),
    ("fig7_control.py", 20001),
    ("fig7_switch_on.py", 8),
    # Ensembles (issue 10): the window, region and control claims as probabilities.
    ("fig6a_fractions.py", 31),
    ("fig6b_fractions.py", 12),
    ("fig6c_fractions.py", 10),
    ("fig7_control_probability.py", 2),
    ("fig6d_fractions.py", 32),
)
#: The trajectory jobs (a few orbits each, single-threaded, their time mostly XLA compiles): run by a second
#: process beside the sweeps (``_report.reproduce._Side``), in this order, then the cycles' curves there too.
#: fig7_control first: it compiles the controlled field's native kernel, which fig7_switch_on (here) loads from
#: the disk cache. Last, it still compiled when a quick run here reached fig7_switch_on, which compiled it
#: again (17 s of CPU where the cached kernel costs 3 s: two quick runs, cold caches, 2026-12-21).
SIDE_JOBS = ("fig7_control.py", "fig3_modes.py", "fig4b_trajectories.py", "fig5_onset.py", "fig6d_points.py")
#: Adaptive sampling per job (issue 27), by mode. A map of one orbit per point is refined where its
#: labels change (the 200 x 200 maps of --full; the quick 20 x 20 / 24 x 24 grids are too coarse to gain);
#: the Fig. 6c ensemble map runs its members in rounds until each cell's claim P(chaotic) > 1/2 is decided
#: (in every mode: the report's rows read a sequential file by the rules of _report.fractions).
#: Smoke mode's 4 members get a first round of 2, so that the sequential path runs in the tests too.
#: The cells of the four marked points run every member (``full_at``): the report judges them by claims
#: other than the rule's (sink, periodic, quasi-periodic), which need the fixed ensemble.
ADAPTIVE: dict[str, dict[str, dict[str, Any]]] = {
    "fig6c_inertia_map.py": {"full": {"kind": "refinement", "coarse": 8, "compare": "regime", "guard": 0.02}},
    "fig4_basin.py": {"full": {"kind": "refinement", "coarse": 8, "compare": "attractor", "guard": 0.02}},
    "fig6c_fractions.py": {m: {"kind": "sequential", "outcome": "chaotic", "threshold": 0.5, **rounds,
                               "full_at": [list(p) for p in FIG6D_POINTS.values()]}
                           for m, rounds in (("quick", {"first": 6, "step": 6}), ("full", {"first": 6, "step": 6}),
                                             ("smoke", {"first": 2, "step": 1}))},
    # The 1-D ensembles' rows are claims pooled over windows (and "outside" them): each row's claim is a pool
    # of the rule (Sequential(pools=...)), so the stopping rule decides exactly what the rows ask; 8 members,
    # then 8 more per round while a pool is open (z = 2.12 at each look, each member's runs one draw).
    **{f"{stem}.py": {m: {"kind": "sequential", "outcome": None, "threshold": 0.5, **rounds,
                          "pools": window_pools(stem)}
                      for m, rounds in (("quick", {"first": 8, "step": 8}), ("full", {"first": 8, "step": 8}),
                                        ("smoke", {"first": 2, "step": 1}))}
       for stem in ("fig6a_fractions", "fig6b_fractions")},
    # The control's rows are at the paper's gains 7 and 18, p near 1/2 in both modes: those cells run every
    # member (full_at, a fixed design: the same members and verdicts as the fixed run); the other gains, of
    # which the report makes no claim (the section's outcome table only), run the first 8 members.
    "fig7_control_probability.py": {m: {"kind": "sequential", "outcome": None, "first": f, "step": f,
                                        "full_at": [[7.0, None], [18.0, None]]}
                                    for m, f in (("quick", 8), ("full", 8), ("smoke", 2))},
}


def sweeps_dir() -> Path:
    """The sweep scripts: ``helijax/sweeps`` in an installed wheel, ``sweeps/`` of a source checkout."""
    here = Path(__file__).resolve().parents[1]  # the helijax package
    for d in (here / "sweeps", here.parent / "sweeps"):
        if (d / JOBS[0][0]).is_file():
            return d
    raise SweepError(f"sweep scripts not found in {here / 'sweeps'} or {here.parent / 'sweeps'}: "
                     "reinstall helijax (pip install .)")


# --- the report --------------------------------------------------------------------


@dataclasses.dataclass
class Context:
    mode: str
    out: Path
    data: Path
    figs: Path
    progress: bool
    backend: str = "auto"
    rows: list[Row] = dataclasses.field(default_factory=list)
    sections: list[tuple[str, str, list[str]]] = dataclasses.field(default_factory=list)
    timings: dict[str, float] = dataclasses.field(default_factory=dict)
    cpu: dict[str, float] = dataclasses.field(default_factory=dict)  # CPU seconds of this process, per job
    kernel: dict[str, float] = dataclasses.field(default_factory=dict)  # wall seconds in the native lane kernels
    reused: list[str] = dataclasses.field(default_factory=list)  # files kept from an earlier run (--reuse)


def build_specs(mode: str, backend: str = "auto", scripts=None) -> dict[str, Any]:
    """Every figure's spec for ``mode``, built once (some scripts solve for equilibria first).

    Arguments:
        mode: "quick", "full" or "smoke" (see :func:`reproduce`).
        backend: where every Lyapunov run goes ("auto", "native", "xla"); the scripts leave it "auto".
        scripts: only these jobs' scripts (names as in :data:`JOBS`); default all.
    """
    check_backend(backend)
    specs = {}
    for script, quick in JOBS:
        if scripts is not None and script not in scripts:
            continue
        build = load_sweep_script(str(sweeps_dir() / script))
        if mode == "smoke":
            spec = shorten(build(SMOKE_RESOLUTION.get(script, 201)))
        else:
            spec = build(quick if mode == "quick" else None)
        specs[script] = with_adaptive(with_backend(spec, backend), script, mode)
    return specs


def check_backend(backend: str) -> str:
    """``backend`` resolved ("auto" -> native on a CPU with numba); a one-line :class:`SweepError` otherwise."""
    from .._engine import BACKENDS, resolve_backend

    if backend not in BACKENDS:
        raise SweepError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    try:
        return resolve_backend(backend)
    except ValueError as exc:
        raise SweepError(str(exc)) from None


def with_backend(spec, backend: str):
    """``spec`` with its Lyapunov runs on ``backend`` (a sweep, or the spectra of a runs spec)."""
    return spec if backend == "auto" else dataclasses.replace(spec, backend=backend)


def with_adaptive(spec, script: str, mode: str):
    """``spec`` with this job's adaptive sampling in ``mode`` (:data:`ADAPTIVE`), if it has one.

    ``HELIJAX_NO_ADAPTIVE=1`` in the environment leaves every job as its script builds it (the
    non-adaptive reproduction, to compare verdicts and times with; a file of the other kind is then
    refused on resume, as any other config)."""
    import os

    from .._sweep.refinement import refinement_from

    if os.environ.get("HELIJAX_NO_ADAPTIVE") == "1":
        return spec
    opt = ADAPTIVE.get(script, {}).get(mode)
    return spec if opt is None else dataclasses.replace(spec, adaptive=refinement_from(opt))


# --- the announced time: a cost model calibrated by a measured rate on this machine ------------------
#
# expected = SPEC_SECONDS + max(sweeps, beside) + here(the analysis's reference seconds),
# here(s) = s x (kappa x REFERENCE_RATE / rate + 1 - kappa)   (kappa: the part's KERNEL_SHARE),
#
# where ``sweeps`` sums here() of the jobs this process runs, and ``beside`` those of the
# second process's (:data:`SIDE_JOBS`, then the cycles' curves, :data:`CYCLE_SECONDS`): the two run at
# the same time, and the analysis waits for both. A job's reference seconds are scaled to its point-steps
# and its adaptive share.
#
# ``rate`` is the point-steps per second this machine integrates, measured by :func:`probe`
# just before the announcement (a chaotic batch, every lane every step): the model's only
# machine-dependent input; it scales the kernels' share of each part's time only (:data:`KERNEL_SHARE`). A job's reference seconds are a quiet run of it on the reference machine
# (2 AMD EPYC cores) without adaptivity, where the probe measured REFERENCE_RATE; they carry what
# point-steps alone do not (early exits of sinks and escapes, dt refinement, per-job overheads, the
# second process's share of the cores). A job at another resolution scales with its point-steps; an
# adaptive job by the share of that work it integrates (:func:`adaptive_share`: measured side by side for
# the report's jobs). A re-calibration: a quiet run's ``timings.json`` (written next to the report) holds the
# rate and every job's seconds; ``benchmarks/calibrate_estimate.py`` prints the tables from it.

#: The probe's rate on the reference machine, quiet (point-steps/s): 35.5-44.3 M in four runs of
#: 2026-12-21 (the probe's own noise, about 12 %).
REFERENCE_RATE = 4.0e7
#: Per mode and job: (seconds of a quiet non-adaptive run on the reference machine, its point-steps), the jobs beside
#: the sweeps at their seconds there. From the quiet runs of 2026-12-21 (2-core AMD EPYC, family 25 model 17;
#: their timings.json in benchmarks/results_estimate_*.json): quick, the mean of a cold-cache run (224 s) and a
#: warm one (258 s), fig6c_fractions divided by its adaptive share; full, the adaptive cold-cache run (646 s) for the
#: jobs it runs as their scripts build them, and a non-adaptive run for the three adaptive jobs. Since the native
#: Floquet search (:mod:`helijax._native.flow`), quick's Fig. 6c map is 0.67 of its time then (two quick runs,
#: before and after, back to back, cold caches: 55.7 s and 37.4 s).
JOB_SECONDS: dict[str, dict[str, tuple[float, float]]] = {
    # From the run of 15:10 on a 2-core AMD EPYC Zen 3 (benchmarks/results_estimate_full_zen3.json; cold caches,
    # its probe 18.7 M/s): each job's kernel seconds at REFERENCE_RATE, the rest as measured, an adaptive job's
    # divided by its ADAPTIVE_WORK share (``benchmarks/calibrate_estimate.py``).
    "full": {"fig3_modes.py": (31.4, 1.4e6), "fig4_basin.py": (606.4, 8e9), "fig4b_trajectories.py": (7.2, 2.1e6),
             "fig5_onset.py": (4.9, 8e5), "fig6a_Iz.py": (16.3, 3e8), "fig6b_Iy.py": (8.5, 3e8),
             "fig6c_inertia_map.py": (399.6, 2e10), "fig6d_points.py": (25.1, 4e6), "fig7_control.py": (33.2, 1.2e6),
             "fig7_switch_on.py": (5.5, 7.68e7), "fig6a_fractions.py": (58.7, 9.76e8),
             "fig6b_fractions.py": (43.0, 9.28e8), "fig6c_fractions.py": (186.5, 4.608e9),
             "fig7_control_probability.py": (35.5, 9.216e8), "fig6d_fractions.py": (9.4, 2.56e8)},
    # quick: from the Quickstart run of 15:30 on the same Zen 3 (fresh clone and venv, cold caches, its probe 19.2 M/s;
    # benchmarks/results_estimate_quick_zen3.json), converted as full's.
    "quick": {"fig3_modes.py": (32.3, 1.4e6), "fig4_basin.py": (50.5, 1.152e8), "fig4b_trajectories.py": (6.7, 2.1e6),
              "fig5_onset.py": (7.0, 8e5), "fig6a_Iz.py": (5.1, 3e7), "fig6b_Iy.py": (2.6, 3e7),
              "fig6c_inertia_map.py": (25.3, 2e8), "fig6d_points.py": (22.5, 4e6), "fig7_control.py": (34.2, 1.2e6),
              "fig7_switch_on.py": (3.0, 9.6e6), "fig6a_fractions.py": (49.9, 4.96e8),
              "fig6b_fractions.py": (22.5, 3.84e8), "fig6c_fractions.py": (53.5, 8e8),
              "fig7_control_probability.py": (19.9, 2.304e8), "fig6d_fractions.py": (16.4, 2.56e8)},
}
#: Per mode and job, its seconds now over its seconds when the tables were measured: a change of the work since,
#: measured side by side on one machine (warm caches, the same hour). 2026-12-21: a chaotic lane's broadband
#: evidence window is no longer run on (``_analysis.evidence.evidence_batch``); the Fig. 4 basin map is the job
#: with many chaotic lanes. Measured alone, old code against new, back to back on a 2-core Zen 3: full (200 x 200,
#: adaptive) 63.9 s -> 34.1 s; quick (24 x 24) 12.3 s -> 8.3 s.
SINCE_TABLES: dict[str, dict[str, float]] = {"full": {"fig4_basin.py": 0.53}, "quick": {"fig4_basin.py": 0.67}}
#: A job the tables do not know: reference seconds per point-step (the Fig. 6c map's), and a fixed cost.
SECONDS_PER_STEP, JOB_FIXED_SECONDS = 563.0 / 2e10, 2.0
#: The share of the non-adaptive work that a job's adaptive sampling (:data:`ADAPTIVE`) leaves: quick, measured
#: side by side in one process (CPU seconds); full, the adaptive reproduction's wall seconds over the
#: non-adaptive one's (the Fig. 6c map's Floquet output runs at its computed points only, where the cycles are).
#: The 1-D ensembles and the control (both modes): CPU shares from benchmarks/ensemble_pools.py
#: (results_ensemble_pools.json; members 0.25, 0.25 and 0.5 of the fixed runs, exactly; each sequential run
#: went first and paid the compiles it shares with the fixed one); quick fig6a measured 0.54 as that process's
#: first job (the kernel's and analyses' compiles), 0.3 here as its full run and the quick fig6b one measured.
ADAPTIVE_WORK: dict[str, dict[str, float]] = {
    "quick": {"fig6c_fractions.py": 0.6, "fig6a_fractions.py": 0.3, "fig6b_fractions.py": 0.26,
              "fig7_control_probability.py": 0.52},
    # full: wall seconds of the adaptive run over the non-adaptive one's (2026-12-21); the last three CPU shares.
    # The map's and fig6c_fractions' since the native Floquet search: times 142.4 / 283.8 and 77.0 / 84.2, the
    # adaptive runs after and before it (cold caches; benchmarks/results_estimate_full_native_floquet.json).
    "full": {"fig6c_inertia_map.py": 0.21, "fig4_basin.py": 0.168, "fig6c_fractions.py": 0.478,
             "fig6a_fractions.py": 0.27, "fig6b_fractions.py": 0.3, "fig7_control_probability.py": 0.64},
}
#: The analysis after the sweeps (equilibria, the chaos and onset ensembles, continuation, figures) and the
#: seconds before the first job (imports, the scripts' equilibrium searches), quiet on the reference machine.
ANALYSIS_SECONDS = {"smoke": 30.0, "quick": 46.0, "full": 41.0}
#: The cycles' curves (``_report.bifurcation.cycle_curves``), computed by the second process after its jobs.
CYCLE_SECONDS = {"smoke": 0.0, "quick": 29.0, "full": 59.0}  # since the native corrector (31 s and 65 s there)
#: The analysis's inputs that read no file (``_report.analyse.file_free``), computed by the second process after
#: the cycles' curves.
INPUT_SECONDS = {"smoke": 0.0, "quick": 70.0, "full": 92.0}
SPEC_SECONDS = {"smoke": 10.0, "quick": 35.0, "full": 34.0}
#: Per mode and part, the share of its reference seconds spent in the native lane kernels (the Lyapunov
#: runs, the evidence windows, the variational flows: ``_native.kernel.kernel_seconds``), the part that the
#: probe's rate predicts. The rest (compiles, XLA, Python, the evidence's spectra, the store) is taken to run
#: at the reference machine's speed. Why: the probe is one SIMD loop, and SIMD width differs between CPUs more
#: than the rest does. On a 2-core AMD EPYC Zen 3 (AVX2; the reference is a Zen 4 with AVX-512) the probe
#: read 13-20 M point-steps/s against 40 M, and the full run took 1.4x the reference's time, not 2-3x
#: (2026-12-21: 674 s announced as 1376 s by the probe alone).
#: Measured on that Zen 3 run (``kernel_s`` in its timings.json) and converted to the reference machine:
#: ``K r / (K r + (W - K) R)``, ``K`` the kernel seconds, ``W`` the wall seconds, ``r`` its probe, ``R`` the
#: reference rate (``benchmarks/calibrate_estimate.py`` prints them).
KERNEL_SHARE: dict[str, dict[str, float]] = {
    "full": {"fig3_modes.py": 0.013, "fig4_basin.py": 0.316, "fig4b_trajectories.py": 0.079, "fig5_onset.py": 0.057,
             "fig6a_Iz.py": 0.656, "fig6b_Iy.py": 0.686, "fig6c_inertia_map.py": 0.548, "fig6d_points.py": 0.062,
             "fig7_control.py": 0.004, "fig7_switch_on.py": 0.339, "fig6a_fractions.py": 0.319,
             "fig6b_fractions.py": 0.551, "fig6c_fractions.py": 0.508, "fig7_control_probability.py": 0.546,
             "fig6d_fractions.py": 0.468, "analysis": 0.0, "cycles": 0.092, "inputs": 0.04},
    "quick": {"fig3_modes.py": 0.012, "fig4_basin.py": 0.096, "fig4b_trajectories.py": 0.084, "fig5_onset.py": 0.064,
              "fig6a_Iz.py": 0.357, "fig6b_Iy.py": 0.416, "fig6c_inertia_map.py": 0.398, "fig6d_points.py": 0.052,
              "fig7_control.py": 0.004, "fig7_switch_on.py": 0.091, "fig6a_fractions.py": 0.27,
              "fig6b_fractions.py": 0.533, "fig6c_fractions.py": 0.368, "fig7_control_probability.py": 0.347,
              "fig6d_fractions.py": 0.33, "analysis": 0.0, "cycles": 0.046, "inputs": 0.04},
}
#: A part the tables do not know.
DEFAULT_KERNEL_SHARE = 0.3
#: Where the probe's kernel came from numba's disk cache (:attr:`Probe.warm`: an earlier run's caches are
#: there), every part's seconds outside the kernels, and the seconds before the first job, times this: the
#: tables are cold-cache runs, and a warm run does not compile its kernels and XLA programs again. From a cold and a
#: warm full run back to back on a 2-core Zen 3 (418 s and 344 s, 2026-12-22; 0.64 before every XLA program
#: reached the persistent cache: ``_runtime.PERSIST_MIN_COMPILE_S``).
WARM_REST = 0.60


@dataclasses.dataclass(frozen=True)
class Probe:
    """What :func:`probe` measured: the model's machine-dependent inputs.

    Attributes:
        rate: point-steps per wall second (the best repeat's).
        cpu_rate: point-steps per CPU second of this process (the best repeat's).
        warm: whether numba loaded the probe's kernel from its disk cache (or this process had it already):
            the caches of an earlier run are there, and the run will not pay its compiles
            (:data:`WARM_REST`). False on the XLA backend, whose compile cache this does not see.
    """

    rate: float
    cpu_rate: float
    warm: bool


def probe(backend: str = "auto", points: int = 128, seconds: float = 100.0, repeats: int = 5) -> Probe:
    """This machine's speed now: a batch of chaotic orbits (Sect. 3.2's start, every lane runs every step,
    k = 3, dt = 2 ms, the maps' settings), best of ``repeats`` after a first call that compiles or loads
    the kernel. About 2 s on 2 cores after the kernel's compile (its first call tells a warm cache).

    Each repeat is 6.4 M point-steps (0.2-0.3 s here): at 40 s per orbit, best of 3, the probe's repeats
    were 0.1 s and its rate moved by 30 % between two runs on the same quiet machine."""
    import time

    import numpy as np

    from .._native.kernel import first_calls
    from .._paper import CHAOS_Y0
    from .._sweep import Axis, SweepSpec
    from .._sweep.tiles import TileRunner

    resolved = check_backend(backend)
    spec = SweepSpec("rate", axes=(Axis.linspace("I_z", 0.2799, 0.2801, points),), y0=CHAOS_Y0, k=3, dt=2e-3,
                     t_transient=0.0, t_measure=seconds, early_exit=False, refine=0, outputs=("regime", "lyapunov"),
                     backend=resolved)
    runner = TileRunner(spec)
    flat = np.arange(points)
    before = first_calls()
    runner(flat[:runner.tile_size])
    warm = resolved == "native" and first_calls()["compiled"] == before["compiled"]
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        for i in range(0, points, runner.tile_size):
            runner(flat[i:i + runner.tile_size])
        best, best_cpu = min(best, time.perf_counter() - t), min(best_cpu, time.process_time() - c)
    steps = points * round(seconds / spec.dt)
    return Probe(steps / best, steps / max(best_cpu, 1e-9), warm)


def adaptive_share(spec, script: str | None, mode: str) -> float:
    """The share of a job's non-adaptive work its adaptive sampling integrates: measured for the report's
    jobs (:data:`ADAPTIVE_WORK`); for another spec, its planned minimum (a Refinement's coarse grid and
    guard; a Sequential's first round), which a map with few borders or cells decided early approaches."""
    from .._sweep.refinement import Refinement

    a = getattr(spec, "adaptive", None)
    if a is None:
        return 1.0
    if script in ADAPTIVE_WORK.get(mode, {}):
        return ADAPTIVE_WORK[mode][script]
    if isinstance(a, Refinement):
        steps = a.strides(len(spec.axes))
        coarse = 1.0
        for s, ax in zip(steps, spec.axes):
            coarse *= min(1.0, (len(ax.values) // s + 1) / len(ax.values))
        return min(1.0, coarse + a.guard)
    return min(1.0, a.first / spec.ensemble.n)


def expected_seconds(specs: dict[str, Any], rate: float, mode: str = "full",
                     left: dict[str, float] | None = None, warm: bool = False) -> float:
    """The announced wall time (the model above) of ``specs`` (script -> spec); ``rate`` from
    :func:`probe`, point-steps/s; ``left``: per script the share of its work still to do (default 1:
    all; :func:`work_left` reads it from the files a resumed or ``--reuse`` run finds); ``warm``: the probe's
    :attr:`Probe.warm`."""
    left = left or {}
    return expected_from_work([(script, point_steps(spec), adaptive_share(spec, script, mode) * left.get(script, 1.0))
                               for script, spec in specs.items()], rate, mode, warm)


def work_left(data: Path, scripts) -> dict[str, float]:
    """Per script, the share of its points not yet in ``data/<stem>.h5`` (0 for a finished file, 1 for none):
    a resumed run or a ``--reuse`` rerun computes only those. A file that cannot be read counts as not done."""
    from .._store import StoreError, sweep_status

    left = {}
    for script in scripts:
        path = Path(data) / f"{script[:-3]}.h5"
        if not path.exists():
            continue
        try:
            st = sweep_status(str(path))
            left[script] = 1.0 - st["points_done"] / max(st["n_points"], 1)
        except StoreError:
            # A trajectory job's file (helijax-runs) is written whole, once its runs are done.
            try:
                import h5py

                with h5py.File(path, "r") as fh:
                    left[script] = 0.0 if "end_time" in fh.attrs else 1.0
            except OSError:
                pass
    return left


def job_seconds(script: str, steps: float, share: float, mode: str) -> float:
    """A job's seconds on the reference machine: its reference run scaled to ``steps`` point-steps, times the
    adaptive ``share`` of that work it integrates, times what changed since the tables' run (:data:`SINCE_TABLES`)."""
    ref = JOB_SECONDS.get(mode, {}).get(script)
    base = steps * SECONDS_PER_STEP + JOB_FIXED_SECONDS if ref is None else ref[0] * steps / ref[1]
    return base * share * SINCE_TABLES.get(mode, {}).get(script, 1.0)


def seconds_here(reference_s: float, part: str, rate: float, mode: str, warm: bool = False) -> float:
    """Reference seconds of one part (a job's script, "analysis" or "cycles") on a machine whose probe measured
    ``rate``: its kernel share (:data:`KERNEL_SHARE`) scaled by ``REFERENCE_RATE / rate``, the rest as it was
    (times :data:`WARM_REST` where the caches are ``warm``)."""
    kappa = KERNEL_SHARE.get(mode, {}).get(part, DEFAULT_KERNEL_SHARE)
    return reference_s * (kappa * REFERENCE_RATE / rate + (1.0 - kappa) * (WARM_REST if warm else 1.0))


def expected_from_work(jobs: list[tuple[str, float, float]], rate: float, mode: str, warm: bool = False) -> float:
    """The model on its inputs: per job (script, point-steps, adaptive share), the measured rate, the mode, and
    whether the caches are warm (:attr:`Probe.warm`)."""
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0:
        raise SweepError(f"the time estimate needs a measured rate > 0 point-steps/s, got {rate!r}")
    here = {script: seconds_here(job_seconds(script, steps, share, mode), script, rate, mode, warm)
            for script, steps, share in jobs}
    sweeps = sum(v for script, v in here.items() if script not in SIDE_JOBS)
    beside = sum(v for script, v in here.items() if script in SIDE_JOBS)
    beside += seconds_here(CYCLE_SECONDS.get(mode, 0.0), "cycles", rate, mode, warm) \
        + seconds_here(INPUT_SECONDS.get(mode, 0.0), "inputs", rate, mode, warm)
    return SPEC_SECONDS.get(mode, 23.0) * (WARM_REST if warm else 1.0) + max(sweeps, beside) \
        + seconds_here(ANALYSIS_SECONDS.get(mode, 100.0), "analysis", rate, mode, warm)


def point_steps(spec) -> float:
    from .._sweep.runs import RunsSpec

    if isinstance(spec, RunsSpec):
        ly = spec.lyapunov
        return 0.0 if ly is None else len(spec.runs) * (ly.t_transient + ly.t_measure) / ly.dt
    return spec.n_lanes * (spec.t_transient + spec.t_measure) / spec.dt  # every member of every point


def shorten(spec):
    """A tiny, short-run version of a figure's spec: exercises the whole pipeline in seconds.

    Used by the test suite only ("smoke" mode); its numbers mean nothing.
    """
    from .._lyapunov import Benettin
    from .._sweep.runs import RunsSpec

    if isinstance(spec, RunsSpec):
        return dataclasses.replace(spec, t1=10.0, n_save=201,
                                   lyapunov=Benettin(dt=1e-3, t_transient=2.0, t_measure=4.0))
    ens = getattr(spec, "ensemble", None)
    ens = None if ens is None else dataclasses.replace(ens, n=min(ens.n, SMOKE_MEMBERS))
    return dataclasses.replace(spec, dt=1e-3, t_transient=2.0, t_measure=4.0,
                               **({"ensemble": ens} if ens is not None else {}))


SMOKE_RESOLUTION = {"fig4_basin.py": 3, "fig6a_Iz.py": 4, "fig6b_Iy.py": 4, "fig6c_inertia_map.py": 3,
                    "fig7_switch_on.py": 2, "fig6a_fractions.py": 3, "fig6b_fractions.py": 2,
                    "fig6c_fractions.py": 2, "fig7_control_probability.py": 2,
                    "fig6d_fractions.py": 4}
#: Members of an ensemble in smoke mode.
SMOKE_MEMBERS = 4
