"""``helijax reproduce``: run the jobs (the trajectory jobs, the cycles' curves and the analysis's inputs that read no file in a second process, beside the sweeps), draw the figures, analyse the files, write report.md.
"""

from __future__ import annotations


import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any

import jax

from .._errors import SweepError
from .._sweep.scripts import run_spec
from .analyse import analyse, file_free, render
from .bifurcation import cycle_curves
from .jobs import JOBS, SIDE_JOBS, Context, build_specs, check_backend, expected_seconds, point_steps, probe, sweeps_dir, work_left

def _kernel_seconds() -> float:
    from .._native.kernel import kernel_seconds

    return kernel_seconds()


def _run_job(ctx: Context, script: str, spec: Any, reuse: bool) -> tuple[str, float, float, bool, float]:
    """One job: (its file, wall s, CPU s of this process, whether the file was reused as it was, wall s in the
    native lane kernels)."""
    stem = script[:-3]
    path = ctx.data / f"{stem}.h5"
    if ctx.mode != "full" and path.exists() and not reuse:
        path.unlink()  # quick results are cheap: never reuse a stale file unless asked to
    t, c, k = time.perf_counter(), time.process_time(), _kernel_seconds()
    if ctx.progress:
        print(f"[{stem}] {point_steps(spec):.3g} point-steps", file=sys.stderr, flush=True)
    # Resuming a file refuses one of another config (one line naming it) and completes a partial one;
    # a finished one only has its whole-sweep datasets recomputed by this helijax.
    summary = run_spec(spec, str(path), resume=ctx.mode == "full" or reuse, progress=ctx.progress,
                       config_text=(sweeps_dir() / script).read_text())
    if not summary["complete"]:
        raise KeyboardInterrupt
    return (str(path), time.perf_counter() - t, time.process_time() - c, reuse and summary["points"] == 0,
            _kernel_seconds() - k)


def _run_jobs(ctx: Context, specs: dict[str, Any], reuse: bool = False) -> dict[str, str]:
    paths = {}
    for script, spec in specs.items():
        stem = script[:-3]
        paths[stem], ctx.timings[stem], ctx.cpu[stem], reused, ctx.kernel[stem] = _run_job(ctx, script, spec, reuse)
        if reused:
            ctx.reused.append(stem)
    return paths


def _side_init(parent: int) -> None:
    """The second process's set-up, before its first computation: one thread, and an exit when the first
    process is gone.

    One thread: the sweeps' native kernel runs a thread per core; a second process computing on more threads
    oversubscribes the 2 cores (measured: a warm quick run took 306 s with the cycles' curves on XLA's
    default threads beside the sweeps, against 224 s cold, where the second process mostly compiled).
    The exit: a SIGTERM or SIGKILL to ``helijax reproduce`` runs none of its clean-up, and the pool's worker
    would go on computing the cycles' curves for minutes."""
    import threading

    os.environ["HELIJAX_THREADS"] = "1"
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false "
                               "intra_op_parallelism_threads=1").strip()

    def watch():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="helijax-orphan-watch").start()


def _side_jobs(ctx: Context, specs: dict[str, Any], reuse: bool) -> dict[str, tuple[str, float, float, bool, float]]:
    """The second process's jobs (:data:`SIDE_JOBS`), one after the other; their progress is one line each."""
    ctx = dataclasses.replace(ctx, progress=False)
    out = {}
    for script, spec in specs.items():
        out[script[:-3]] = _run_job(ctx, script, spec, reuse)
        print(f"[{script[:-3]}] done in {out[script[:-3]][1]:.0f} s (beside the sweeps)", file=sys.stderr, flush=True)
    return out


def _beside(label: str, fn, *args) -> tuple[Any, float, float, float]:
    """``fn(*args)`` in the second process, after its jobs: its result, and its wall, CPU and kernel seconds."""
    t, c, k = time.perf_counter(), time.process_time(), _kernel_seconds()
    out = fn(*args)
    wall = time.perf_counter() - t
    print(f"[{label}] done in {wall:.0f} s (beside the sweeps)", file=sys.stderr, flush=True)
    return out, wall, time.process_time() - c, _kernel_seconds() - k


class _Side:
    """A second process, started before the sweeps: it runs the trajectory jobs (:data:`SIDE_JOBS`), then the
    cycles' curves, then the analysis's inputs (:func:`~helijax._report.analyse.file_free`; the curves and the
    inputs need nothing from the run), while this process runs the sweeps.

    Why: the trajectory jobs are single-threaded and bound by XLA compiles (about 50 s of the quick run), and
    the curves are 60-120 s of shooting (quick; 130 s in --full); the sweeps keep about 1.5 of 2 cores busy. A
    second process fills the rest; a thread would not (the compiles and the numba dispatch hold the GIL). Its
    files are written by the same crash-proof store, so a killed run resumes them like any other. Measured
    (quick, fresh clone, 2-core EPYC): 224 s against 283 s with every job in this process. The inputs moved
    there on 2026-12-21 (Zen 3, the full run's analysis 77 s -> 41 s cold, 42 s -> 25 s warm).
    """

    def __init__(self, ctx: Context, specs: dict[str, Any], reuse: bool, cycles: bool, t_measure: float | None = None):
        import concurrent.futures
        import multiprocessing

        # spawn, not fork: this process has started JAX's threads; the child inherits XLA_FLAGS and the
        # device count that helijax set in the environment, so it computes as this process does.
        self.pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                                           initializer=_side_init, initargs=(os.getpid(),))
        self.jobs = self.pool.submit(_side_jobs, ctx, specs, reuse) if specs else None
        self.cycles = self.pool.submit(_beside, "cycle curves", cycle_curves, ctx.mode) if cycles else None
        # The analysis's inputs that read no file, after the curves: the second process is idle for most of the
        # sweeps. t_measure: Fig. 3's Lyapunov run, whose settings the chaos ensemble takes (None: the rows do it).
        self.early = self.pool.submit(_beside, "analysis inputs", file_free, ctx.mode, ctx.backend, t_measure) \
            if cycles and t_measure is not None else None
        self.ctx = ctx

    def paths(self) -> dict[str, str]:
        """Wait for the jobs: their files, with their seconds entered in the context."""
        paths = {}
        for stem, (path, wall, cpu, reused, kern) in (self.jobs.result() if self.jobs is not None else {}).items():
            paths[stem], self.ctx.timings[stem], self.ctx.cpu[stem], self.ctx.kernel[stem] = path, wall, cpu, kern
            if reused:
                self.ctx.reused.append(stem)
        return paths

    def _result(self, future, label: str) -> Any:
        """Wait for one of :func:`_beside`'s results, with its seconds entered in the context."""
        result, wall, cpu, kern = future.result()
        key = f"{label} (beside)"
        self.ctx.timings[key], self.ctx.cpu[key], self.ctx.kernel[key] = wall, cpu, kern
        return result

    def cycle_curves(self) -> dict[str, Any]:
        return self._result(self.cycles, "cycle curves")

    def early_inputs(self) -> dict[str, Any]:
        """The analysis's inputs (:func:`~helijax._report.analyse.file_free`)."""
        return self._result(self.early, "analysis inputs")

    def close(self, kill: bool = False) -> None:
        if kill:
            for proc in list(getattr(self.pool, "_processes", {}).values()):
                proc.kill()  # a side job of a full run resumes from its file
        self.pool.shutdown(wait=not kill, cancel_futures=kill)


def _prepare_out(out: str) -> Path:
    outp = Path(out)
    try:
        outp.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"cannot create output directory {out}: {exc.strerror}") from None
    if not os.access(outp, os.W_OK):
        raise SweepError(f"output directory is not writable: {outp}")
    return outp


def reproduce(mode: str = "quick", out: str = "reproduction", *, progress: bool = True,
              specs: dict[str, Any] | None = None, announce: bool = False, backend: str = "auto",
              reuse: bool = False) -> str:
    """Run the paper's figures and write ``out/report.md``; returns its path.

    Arguments:
        mode: "quick" (coarse grids), "full" (publication resolution, resumable)
            or "smoke" (tiny grids and short runs: exercises the pipeline, its numbers mean nothing).
        out: the output directory (created; checked before any computation).
        progress: progress bars and per-job lines on stderr.
        specs: the figures' specs, as :func:`build_specs` returns them (default: built here).
        announce: print the expected wall time to stderr before running.
        backend: where the Lyapunov runs go: "native" (numba, CPU), "xla", or "auto" (native on a CPU).
            The verdicts must not depend on it (``benchmarks/backend_verdicts.py`` compares them).
        reuse: keep the result files already in ``out/data`` where their config is this run's (a quick
            run resumes like a full one): the report is rewritten from them by this helijax's rules.
    """
    if mode not in ("quick", "full", "smoke"):
        raise SweepError(f"mode must be 'quick' or 'full', got {mode!r}")
    check_backend(backend)
    outp = _prepare_out(out)  # fail on a bad path before the specs are even built
    t_start = time.perf_counter()
    ctx = Context(mode, outp, outp / "data", outp / "figures", progress, backend)
    ctx.data.mkdir(exist_ok=True)
    ctx.figs.mkdir(exist_ok=True)
    given = specs is not None
    # The second process's specs first, so that it starts while the others are built (equilibrium searches).
    side_specs = {s: sp for s, sp in specs.items() if s in SIDE_JOBS} if given else \
        build_specs(mode, backend, scripts=SIDE_JOBS)
    side_specs = {s: side_specs[s] for s in SIDE_JOBS if s in side_specs}  # SIDE_JOBS' order
    rate = cpu_rate = None
    if announce:
        t_probe = time.perf_counter()
        # This machine's speed now: the model's only machine-dependent input (measured before the second
        # process starts, which would share the cores).
        measured = probe(backend)
        rate, cpu_rate = measured.rate, measured.cpu_rate
        t_probe = time.perf_counter() - t_probe
    fig3 = side_specs.get("fig3_modes.py")
    t3 = None if fig3 is None or getattr(fig3, "lyapunov", None) is None else fig3.lyapunov.t_measure
    side = _Side(ctx, side_specs, reuse, cycles=mode != "smoke", t_measure=t3)
    try:
        if not given:
            rest = build_specs(mode, backend, scripts=[s for s, _ in JOBS if s not in SIDE_JOBS])
            specs = {s: (side_specs.get(s) or rest[s]) for s, _ in JOBS}
    except BaseException:
        side.close(kill=True)
        raise
    estimate = None
    if announce:
        # A resumed full run, or a --reuse rerun, computes only what its files lack.
        left = work_left(ctx.data, specs) if (mode == "full" or reuse) else None
        estimate = expected_seconds(specs, rate, mode, left, measured.warm)
        print(announcement(mode, out, estimate, rate, t_probe, measured.warm), file=sys.stderr)
    try:
        ctx.timings["specs"] = time.perf_counter() - t_start
        t0 = time.perf_counter()
        paths = _run_jobs(ctx, {s: sp for s, sp in specs.items() if s not in SIDE_JOBS}, reuse)
        paths.update(side.paths())
        paths = {s[:-3]: paths[s[:-3]] for s in specs}  # the jobs' order
        t, c, k = time.perf_counter(), time.process_time(), _kernel_seconds()
        analyse(ctx, paths, cycles=side.cycle_curves if side.cycles is not None else None,
                early=side.early_inputs if side.early is not None else None)
        ctx.timings["analysis"] = time.perf_counter() - t
        ctx.cpu["analysis"] = time.process_time() - c
        ctx.kernel["analysis"] = _kernel_seconds() - k
    except BaseException:
        side.close(kill=True)
        raise
    side.close()
    ctx.timings["total"] = time.perf_counter() - t0
    if estimate is not None:
        ctx.timings["announced estimate"] = estimate
        ctx.timings["since the start"] = time.perf_counter() - t_start
        _write_calibration(ctx, specs, rate, cpu_rate, estimate, measured.warm)
    text = render(ctx)
    report = outp / "report.md"
    tmp = report.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, report)
    return str(report)


def _write_calibration(ctx: Context, specs: dict[str, Any], rate: float, cpu_rate: float, estimate: float,
                       warm: bool = False) -> None:
    """``out/timings.json``: the estimate against what happened, and per job its seconds here and scaled to the
    reference machine (x rate / REFERENCE_RATE) beside the model's, the numbers the cost model's tables hold
    (``_report.jobs``; CPU seconds too, less sensitive to other users' load)."""
    import json

    from .jobs import REFERENCE_RATE, adaptive_share, job_seconds, seconds_here

    jobs = {}
    scale = rate / REFERENCE_RATE  # seconds here -> seconds on the reference machine
    for script, spec in specs.items():
        stem = script[:-3]
        if stem in ctx.timings:
            ps, share = point_steps(spec), adaptive_share(spec, script, ctx.mode)
            jobs[script] = {"wall_s": ctx.timings[stem], "cpu_s": ctx.cpu.get(stem), "kernel_s": ctx.kernel.get(stem),
                            "point_steps": ps,
                            "reference_s": ctx.timings[stem] * scale,
                            "model_reference_s": job_seconds(script, ps, share, ctx.mode),
                            "model_here_s": seconds_here(job_seconds(script, ps, share, ctx.mode), script, rate,
                                                         ctx.mode, warm),
                            "adaptive_share_assumed": share}
    out = {"mode": ctx.mode, "rate_point_steps_per_s": rate, "cpu_rate_point_steps_per_cpu_s": cpu_rate,
           "reference_rate": REFERENCE_RATE, "warm_caches": warm, "estimate_s": estimate, "analysis_cpu_s": ctx.cpu.get("analysis"),
           "measured_s": ctx.timings["since the start"], "specs_s": ctx.timings.get("specs"),
           "analysis_s": ctx.timings.get("analysis"), "analysis_reference_s": ctx.timings.get("analysis", 0.0) * scale,
           "cycles_s": ctx.timings.get("cycle curves (beside)"), "cycles_cpu_s": ctx.cpu.get("cycle curves (beside)"),
           "cycles_kernel_s": ctx.kernel.get("cycle curves (beside)"), "analysis_kernel_s": ctx.kernel.get("analysis"),
           "analysis_inputs_s": ctx.timings.get("analysis inputs (beside)"),
           "analysis_inputs_kernel_s": ctx.kernel.get("analysis inputs (beside)"),
           "beside": sorted(s for s in SIDE_JOBS if s in jobs),
           "load_average": os.getloadavg()[0], "jobs": jobs}
    (ctx.out / "timings.json").write_text(json.dumps(out, indent=1), encoding="utf-8")


def announcement(mode: str, out: str, estimate: float, rate: float, probe_s: float, warm: bool = False) -> str:
    """The line printed before a run: the expected time, and the rate (and caches) it was computed from."""
    where = (f" on this machine ({jax.local_device_count()} devices); results in {out}/data, resumable with --{mode}"
             if mode == "full" else "")
    return (f"helijax reproduce --{mode}: expected about {estimate / 60:.1f} min{where} "
            f"(from {rate / 1e6:.0f} M point-steps/s measured in {probe_s:.1f} s, "
            f"{'warm caches' if warm else 'cold caches: compiles included'})")


def main_reproduce(mode: str, out: str, progress: bool = True, backend: str = "auto", reuse: bool = False) -> int:
    print(reproduce(mode, out, progress=progress, announce=True, backend=backend, reuse=reuse))
    return 0
