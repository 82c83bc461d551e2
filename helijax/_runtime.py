"""Process-wide JAX set-up, applied once when helijax is imported.

* float64 by default: identities are checked to 1e-6 relative and tighter.
* Every CPU core is a JAX device (``jax_num_cpu_devices``), so sweeps shard
  tiles over all cores with no user action. ``HELIJAX_CPU_DEVICES=N``
  overrides the count.
* Reproducible arithmetic: XLA:CPU contracts a*b+c into FMA instructions in
  vectorised loops but not always in scalar code, so the same point rounds
  differently alone and inside a batch. A chaotic orbit amplifies that ulp
  to O(1) within ~40 s (L1 ~ 1/s), and a sweep's results would then depend
  on its tile size. Capping the instruction set at AVX (no FMA) makes a
  point's result independent of its batch, at a measured cost of ~2 % on
  the Lyapunov kernel. ``HELIJAX_REPRODUCIBLE=0`` opts out.

Both settings act only if the JAX backend has not started yet; otherwise
helijax leaves it alone and :func:`runtime_info` says so.
"""

from __future__ import annotations

import os

import jax

_STATE: dict[str, object] = {}


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # private API moved: assume started, change nothing
        return True


#: Programs that took at least this long to compile (s) are stored in the persistent cache.
PERSIST_MIN_COMPILE_S = 0.0


def configure() -> None:
    jax.config.update("jax_enable_x64", True)
    if _STATE:
        return
    # The persistent compilation cache: a sweep script run again, or a Dask
    # worker, loads its XLA programs instead of compiling them (HELIJAX_JAX_CACHE
    # moves it; an empty value turns it off).
    cache = os.environ.get("HELIJAX_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "helijax", "jax"))
    if cache and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", cache)
        # Every program, however short its compile: JAX's default (1 s) stored none of the sweeps' 0.01-0.6 s
        # programs (the outputs', the Floquet search's, the regime rules' op-by-op ones), which every process
        # compiled again: 37 of them (5.9 s) in a warm full Fig. 6c map, 353 (9 s) in fig6c_fractions.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", PERSIST_MIN_COMPILE_S)
        _STATE["compilation_cache"] = cache
    started = _backend_started()
    _STATE["configured_before_backend"] = not started
    if started:
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("HELIJAX_REPRODUCIBLE", "1") != "0" and "xla_cpu_max_isa" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_max_isa=AVX").strip()
        _STATE["max_isa"] = "AVX"
    n = os.environ.get("HELIJAX_CPU_DEVICES")
    try:
        n_dev = int(n) if n else cpu_cores()
    except ValueError:
        raise ValueError(f"HELIJAX_CPU_DEVICES must be an integer, got {n!r}") from None
    try:
        jax.config.update("jax_num_cpu_devices", max(1, int(n_dev or 1)))
        _STATE["cpu_devices"] = n_dev
    except Exception:  # older jax without the option: one CPU device
        pass


def cpu_cores() -> int:
    """The cores this process may run on (its affinity mask where the OS has one): the one home of the count."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def runtime_info() -> dict[str, object]:
    """What helijax set up, and the devices JAX sees (starts the backend)."""
    devs = jax.local_devices()
    return {
        **_STATE,
        "backend": jax.default_backend(),
        "device_kind": devs[0].device_kind if devs else "none",
        "device_count": len(devs),
        "x64": bool(jax.config.jax_enable_x64),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
