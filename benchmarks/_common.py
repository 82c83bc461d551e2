"""Shared bits of the benchmark scripts: what machine this ran on, and the JSON output."""

from __future__ import annotations

import json
import os
import platform


def cpu_model() -> str:
    """The CPU's name and, on Linux, its vendor/family/model numbers (a KVM guest's name is often just "Intel Xeon")."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return f"{line.split(':', 1)[1].strip()} ({cpu_id()})"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_id() -> str:
    """The CPU's vendor, family and model numbers (which generation a brand name like "Intel Xeon" is)."""
    fields = {}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, val = line.partition(":")
                key = key.strip()
                if key in ("vendor_id", "cpu family", "model") and key not in fields:
                    fields[key] = val.strip()
                if not line.strip():
                    break
    except OSError:
        return "unknown"
    return f"{fields.get('vendor_id', '?')} family {fields.get('cpu family', '?')} model {fields.get('model', '?')}"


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
