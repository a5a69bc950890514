"""``binpick evaluate-sim [--json] [--model CKPT] [--gripper FILE] [--parts ...] [--heaps N] [--attempts A]``

The paper's experiment in simulation (:mod:`sim.evaluate`): held-out synthetic heaps of each
part, top-1 grasp per attempt, 6-DoF (predicted approach) against 4-DoF (straight down), judged
against ground truth, the targeted part removed between attempts. ``--json`` prints
``{"per_part": {NAME: {"six_dof", "four_dof", "attempts", "wide", ...}}, "config", "model", "seconds"}``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import tyro

from store.errors import ConfigError


@dataclass
class EvaluateSimArgs:
    """6-DoF against 4-DoF top-1 picking on held-out synthetic heaps."""

    json: bool = False
    """Print one JSON object instead of a table."""
    model: Path | None = None
    """Checkpoint folder (default: the committed model/default/)."""
    gripper: Path | None = None
    """Gripper file; default: the gripper stored with the model."""
    parts: tuple[str, ...] = ("tee", "bracket", "flange", "channel")
    """Parts (sim.parts names or mesh files in metres)."""
    heaps: int = 50
    """Held-out heaps per part."""
    attempts: int = 2
    """Picks per heap, the targeted part removed between them."""
    seed: int = 900_001
    """Base seed of the held-out heaps (datasets are made with other seeds)."""
    workers: int = 1
    """Worker processes."""
    rows: Path | None = None
    """Also append every attempt to this JSON-lines file as it finishes (usable if interrupted)."""
    quiet: bool = False
    """No progress bar."""


def main(argv: list[str]) -> int:
    args = tyro.cli(EvaluateSimArgs, args=argv, prog="binpick evaluate-sim")
    from model.gripper import Gripper
    from sim.evaluate import EvaluateConfig, cached_model, evaluate

    if args.gripper is not None:
        gripper = Gripper.load(args.gripper)
    else:
        gripper = cached_model(args.model).gripper  # the same load the heaps use (one worker)
        if gripper is None:
            raise ConfigError("the model stores no complete gripper; pass --gripper FILE")
    config = EvaluateConfig(
        parts=tuple(args.parts), heaps=args.heaps, attempts=args.attempts, seed=args.seed, workers=args.workers
    )
    result = evaluate(config, gripper, args.model, progress=not args.quiet, rows_path=args.rows)
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"{'part':<10} {'wide':<5} {'attempts':>8} {'6-DoF':>7} {'4-DoF':>7}  (model {result['model']}, {result['seconds']} s)"
    )
    for name, row in result["per_part"].items():
        print(f"{name:<10} {row['wide']!s:<5} {row['attempts']:>8} {row['six_dof']:>7.1%} {row['four_dof']:>7.1%}")
    return 0
