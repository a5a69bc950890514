"""Every benchmark section, run in order and merged into one JSON object with the machine's description.

Each section is a module of this package exposing ``run(quick: bool) -> dict``; the results merge
into one object (flat keys such as ``load_ensenso_ms`` and nested sections such as ``store`` and
``app``) to which ``machine`` is added. ``binpick bench`` (:mod:`cli.bench`) prints it.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

from store.errors import ConfigError
from store.machine import machine_info

#: section name -> module with ``run(quick: bool) -> dict``; order is the order they run in.
SECTIONS: dict[str, str] = {
    "load": "bench.load",
    "matcher": "bench.matcher",
    "store": "bench.db",
    "sample": "bench.sample",
    "cnn": "bench.cnn",
    "sim": "bench.sim",
    "retrain": "bench.retrain",
    "model": "bench.model_loop",
    "app": "bench.app",
    "picks": "bench.picks",
    "picks-memory": "bench.picks_memory",
}
#: sections that run only when named with ``--only`` (long)
OPTIONAL: dict[str, str] = {"active-learning": "bench.active_learning"}


def run_benchmarks(sections: list[str], quick: bool) -> dict[str, Any]:
    """The merged results of ``sections`` (every one of :data:`SECTIONS` when empty; those of
    :data:`OPTIONAL` only when named), ``machine`` first."""
    known = {**SECTIONS, **OPTIONAL}
    unknown = [s for s in sections if s not in known]
    if unknown:
        raise ConfigError(f"--only: unknown section(s) {', '.join(unknown)}; choose from {', '.join(known)}")
    results: dict[str, Any] = {"machine": machine_info()}
    for name in sections or list(SECTIONS):
        module = importlib.import_module(known[name])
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
