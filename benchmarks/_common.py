"""Shared bits of the benchmark scripts: what machine this ran on, and the JSON output."""

from __future__ import annotations

import json
import os
import platform


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    import jax

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "platform": platform.platform(),
            "jax": jax.__version__, "devices": jax.local_device_count(),
            "device_kind": jax.local_devices()[0].device_kind, "xla_flags": os.environ.get("XLA_FLAGS", "")}


def finish(out: dict, path: str | None) -> dict:
    """Attach the machine description and write ``out`` as JSON to ``path`` (if given)."""
    out = {"machine": machine_info(), **out}
    if path:
        with open(path, "w") as fh:
            json.dump(out, fh, indent=2)
    return out
