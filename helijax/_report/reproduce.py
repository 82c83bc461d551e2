"""``helijax reproduce``: run the jobs, draw the figures, analyse the files, write report.md.
"""

from __future__ import annotations


import os
import sys
import time
from pathlib import Path
from typing import Any

import jax

from .._errors import SweepError
from .._sweep.scripts import run_spec
from .analyse import analyse, render
from .jobs import Context, build_specs, check_backend, expected_seconds, measure_rate, point_steps, sweeps_dir

def _run_jobs(ctx: Context, specs: dict[str, Any], reuse: bool = False) -> dict[str, str]:
    paths = {}
    for script, spec in specs.items():
        stem = script[:-3]
        path = ctx.data / f"{stem}.h5"
        if ctx.mode != "full" and path.exists() and not reuse:
            path.unlink()  # quick results are cheap: never reuse a stale file unless asked to
        t, c = time.perf_counter(), time.process_time()
        if ctx.progress:
            print(f"[{stem}] {point_steps(spec):.3g} point-steps", file=sys.stderr, flush=True)
        # Resuming a file refuses one of another config (one line naming it) and completes a partial one;
        # a finished one only has its whole-sweep datasets recomputed by this helijax.
        summary = run_spec(spec, str(path), resume=ctx.mode == "full" or reuse, progress=ctx.progress,
                           config_text=(sweeps_dir() / script).read_text())
        if not summary["complete"]:
            raise KeyboardInterrupt
        ctx.timings[stem] = time.perf_counter() - t
        ctx.cpu[stem] = time.process_time() - c
        if reuse and summary["points"] == 0:
            ctx.reused.append(stem)
        paths[stem] = str(path)
    return paths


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
    specs = specs if specs is not None else build_specs(mode, backend)
    t_specs = time.perf_counter() - t_start
    estimate = rate = cpu_rate = None
    if announce:
        t = time.perf_counter()
        # This machine's speed now: the model's only machine-dependent input.
        rate, cpu_rate = measure_rate(backend, cpu=True)
        estimate = expected_seconds(specs, rate, mode)
        print(announcement(mode, out, estimate, rate, time.perf_counter() - t), file=sys.stderr)
    ctx = Context(mode, outp, outp / "data", outp / "figures", progress, backend)
    ctx.timings["specs"] = t_specs
    ctx.data.mkdir(exist_ok=True)
    ctx.figs.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    paths = _run_jobs(ctx, specs, reuse)
    t, c = time.perf_counter(), time.process_time()
    analyse(ctx, paths)
    ctx.timings["analysis"] = time.perf_counter() - t
    ctx.cpu["analysis"] = time.process_time() - c
    ctx.timings["total"] = time.perf_counter() - t0
    if estimate is not None:
        ctx.timings["announced estimate"] = estimate
        ctx.timings["since the start"] = time.perf_counter() - t_start
        _write_calibration(ctx, specs, rate, cpu_rate, estimate)
    text = render(ctx)
    report = outp / "report.md"
    tmp = report.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, report)
    return str(report)


def _write_calibration(ctx: Context, specs: dict[str, Any], rate: float, cpu_rate: float, estimate: float) -> None:
    """``out/timings.json``: the estimate against what happened, and per job its seconds here and scaled to the
    reference machine (x rate / REFERENCE_RATE) beside the model's, the numbers the cost model's tables hold
    (``_report.jobs``; CPU seconds too, less sensitive to other users' load)."""
    import json

    from .jobs import REFERENCE_RATE, adaptive_share, job_seconds

    jobs = {}
    scale = rate / REFERENCE_RATE  # seconds here -> seconds on the reference machine
    for script, spec in specs.items():
        stem = script[:-3]
        if stem in ctx.timings:
            ps, share = point_steps(spec), adaptive_share(spec, script, ctx.mode)
            jobs[script] = {"wall_s": ctx.timings[stem], "cpu_s": ctx.cpu.get(stem), "point_steps": ps,
                            "reference_s": ctx.timings[stem] * scale,
                            "model_reference_s": job_seconds(script, ps, share, ctx.mode),
                            "adaptive_share_assumed": share}
    out = {"mode": ctx.mode, "rate_point_steps_per_s": rate, "cpu_rate_point_steps_per_cpu_s": cpu_rate,
           "reference_rate": REFERENCE_RATE, "estimate_s": estimate, "analysis_cpu_s": ctx.cpu.get("analysis"),
           "measured_s": ctx.timings["since the start"], "specs_s": ctx.timings.get("specs"),
           "analysis_s": ctx.timings.get("analysis"), "analysis_reference_s": ctx.timings.get("analysis", 0.0) * scale,
           "load_average": os.getloadavg()[0], "jobs": jobs}
    (ctx.out / "timings.json").write_text(json.dumps(out, indent=1), encoding="utf-8")


def announcement(mode: str, out: str, estimate: float, rate: float, probe_s: float) -> str:
    """The line printed before a run: the expected time, and the rate it was computed from."""
    where = (f" on this machine ({jax.local_device_count()} devices); results in {out}/data, resumable with --{mode}"
             if mode == "full" else "")
    return (f"helijax reproduce --{mode}: expected about {estimate / 60:.1f} min{where} "
            f"(from {rate / 1e6:.0f} M point-steps/s measured in {probe_s:.1f} s)")


def main_reproduce(mode: str, out: str, progress: bool = True, backend: str = "auto", reuse: bool = False) -> int:
    print(reproduce(mode, out, progress=progress, announce=True, backend=backend, reuse=reuse))
    return 0
