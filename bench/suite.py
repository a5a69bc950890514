"""Every benchmark section, run in order and merged into one JSON object with the machine's description.

Each section is a module of this package exposing ``run(quick: bool) -> dict``; the results merge
into one object (flat keys such as ``load_ensenso_ms`` and nested sections such as ``store`` and
``app``) to which ``machine`` is added. ``binpick bench`` (:mod:`cli.bench`) prints it.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
from typing import Any

from store.errors import ConfigError

#: section name -> module with ``run(quick: bool) -> dict``; order is the order they run in.
SECTIONS: dict[str, str] = {
    "load": "bench.load",
    "matcher": "bench.matcher",
    "store": "bench.db",
    "sample": "bench.sample",
    "cnn": "bench.cnn",
    "sim": "bench.sim",
    "retrain": "bench.retrain",
    "app": "bench.app",
}


def machine_info() -> dict[str, Any]:
    """CPU model, core counts, memory, Python and torch versions of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem_gib = None
    try:
        mem_gib = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError):
        pass
    info: dict[str, Any] = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "cores_available": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "memory_gib": mem_gib,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
    try:
        import torch

        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except ImportError:
        pass
    return info


def run_benchmarks(sections: list[str], quick: bool) -> dict[str, Any]:
    """The merged results of ``sections`` (all when empty), ``machine`` first."""
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        raise ConfigError(f"--only: unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    results: dict[str, Any] = {"machine": machine_info()}
    for name in sections or list(SECTIONS):
        module = importlib.import_module(SECTIONS[name])
        print(f"bench: running {name} ...", file=sys.stderr, flush=True)
        results.update(module.run(quick=quick))
    return results


def table(results: dict[str, Any], prefix: str = "") -> list[str]:
    """One ``key value`` line per result, nested sections as ``section.key``."""
    lines = []
    for key, value in results.items():
        if isinstance(value, dict):
            lines += table(value, prefix=f"{prefix}{key}.")
        else:
            lines.append(f"{prefix}{key:<28} {value}")
    return lines
