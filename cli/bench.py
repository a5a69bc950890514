"""``binpick bench [--json] [--only SECTION...]``: every benchmark, with the machine it ran on.

Each layer owns its benchmarks in a ``bench`` module exposing ``run(quick: bool) -> dict``; this
command merges their results into one JSON object (flat keys such as ``load_ensenso_ms`` and
nested sections such as ``store`` and ``app``) and adds ``machine``.
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import sys
from dataclasses import dataclass, field
from typing import Any

import tyro

#: section name -> module with ``run(quick: bool) -> dict``; order is the order they run in.
SECTIONS: dict[str, str] = {
    "load": "store.bench",
    "matcher": "store.bench_matcher",
    "store": "store.db.bench",
    "sample": "model.bench_geometry",
    "cnn": "model.bench_cnn",
    "sim": "sim.bench",
    "retrain": "annotator.bench_retrain",
    "app": "viewer.bench",
}


@dataclass
class BenchArgs:
    """Run the benchmarks."""

    json: bool = False
    """Print one JSON object instead of a table."""
    only: list[str] = field(default_factory=list)
    """Run only these sections (of: load, matcher, store, sample, cnn, sim, retrain, app)."""
    quick: bool = False
    """Fewer repetitions (for smoke tests; the numbers are noisier)."""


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
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        from store.errors import ConfigError

        raise ConfigError(f"--only: unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    results: dict[str, Any] = {"machine": machine_info()}
    for name in sections or list(SECTIONS):
        module = importlib.import_module(SECTIONS[name])
        print(f"bench: running {name} ...", file=sys.stderr, flush=True)
        results.update(module.run(quick=quick))
    return results


def _table(results: dict[str, Any], prefix: str = "") -> list[str]:
    lines = []
    for key, value in results.items():
        if isinstance(value, dict):
            lines += _table(value, prefix=f"{prefix}{key}.")
        else:
            lines.append(f"{prefix}{key:<28} {value}")
    return lines


def main(argv: list[str]) -> int:
    args = tyro.cli(BenchArgs, args=argv, prog="binpick bench")
    results = run_benchmarks(args.only, args.quick)
    print(json.dumps(results) if args.json else "\n".join(_table(results)))
    return 0
