"""What this machine's CPU is and offers, as Linux reports it (``/proc/cpuinfo``, what ``lscpu``
shows): the first processor's fields.  Empty where there is no such file (another OS)."""
from __future__ import annotations

import functools
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

CPUINFO = Path("/proc/cpuinfo")


@functools.lru_cache(maxsize=1)
def cpu_fields() -> Mapping[str, str]:
    """The first processor's ``key: value`` fields (``model name``, ``cpu family``, ``flags``, ...),
    read once per process (read-only: every caller shares them)."""
    fields: dict[str, str] = {}
    try:
        text = CPUINFO.read_text()
    except OSError:
        return MappingProxyType(fields)
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break                      # the first processor's block ends
            continue
        key, sep, value = line.partition(":")
        if sep and key.strip() not in fields:
            fields[key.strip()] = value.strip()
    return MappingProxyType(fields)


def cpu_flags() -> set[str]:
    """The CPU's feature flags (``avx2``, ``fma``, ``avx512_bf16``, ``amx_bf16``, ...)."""
    return set(cpu_fields().get("flags", "").split())


def cpu_model(default: str | None = None) -> str | None:
    """The CPU's model name, or ``default`` where it is not reported."""
    return cpu_fields().get("model name") or default
