"""``binpick bench [--json] [--only SECTION...]``: every benchmark, with the machine it ran on.

The benchmarks live in the top-level ``bench`` package, one module per section exposing
``run(quick: bool) -> dict`` (:mod:`bench.suite`); this command parses the flags and prints
their merged results (with ``machine``) as a table or one JSON object.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import tyro


@dataclass
class BenchArgs:
    """Run the benchmarks."""

    json: bool = False
    """Print one JSON object instead of a table."""
    only: list[str] = field(default_factory=list)
    """Run only these sections (of: load, matcher, store, sample, cnn, sim, retrain, model, app, picks,
    picks-memory; and active-learning, which runs only when named here)."""
    quick: bool = False
    """Fewer repetitions (for smoke tests; the numbers are noisier)."""


def main(argv: list[str]) -> int:
    from bench.suite import run_benchmarks, table

    args = tyro.cli(BenchArgs, args=argv, prog="binpick bench")
    results = run_benchmarks(args.only, args.quick)
    print(json.dumps(results) if args.json else "\n".join(table(results)))
    return 0
