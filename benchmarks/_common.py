"""Shared bits of the benchmark scripts: what machine this ran on, and the JSON output."""

from __future__ import annotations

import json
import os
import platform


def cpuinfo() -> dict[str, str]:
    """The first processor's fields in /proc/cpuinfo ({} where there is none)."""
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if not line.strip():
                    break
                key, _, val = line.partition(":")
                fields.setdefault(key.strip(), val.strip())
    except OSError:
        pass
    return fields


def cpu_model() -> str:
    """The CPU's name with its vendor/family/model numbers (a KVM guest's name is often just "Intel Xeon")."""
    info = cpuinfo()
    if "model name" not in info:
        return platform.processor() or platform.machine()
    return (f"{info['model name']} ({info.get('vendor_id', '?')} family {info.get('cpu family', '?')} "
            f"model {info.get('model', '?')})")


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
