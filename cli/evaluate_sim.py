"""``binpick evaluate-sim [--json] [--model CKPT] [--gripper FILE] [--parts ...] [--heaps N] [--rows FILE] [--pick-log FILE.jsonl]``

The paper's experiment in simulation (:mod:`sim.evaluate`): held-out synthetic heaps of each
part emptied pick by pick, the 6-DoF arm (predicted approach) driving the heap, the 4-DoF arm
(straight down) and the baselines (random, topmost, analytic) judged on the same heap states
against ground truth. The experiment's flags are :class:`sim.evaluate.config.EvaluateConfig`'s
fields (``--no-ceilings`` sets its ``ceilings`` off). ``--json`` prints ``{"per_part": {NAME:
{"six_dof", "four_dof", "four_dof_same", "attempts", "heaps", "wide", "six_dof_ci",
"four_dof_ci", "lead", "lead_ci", "lead_same", "discordant", "clearance", "ceiling_six_dof",
"ceiling_four_dof", "ceiling_six_dof_attempted", "six_dof_of_ceiling", "vertical_fails_share",
"baselines", ...}}, "config", "model", "seconds"}`` (:func:`sim.evaluate.summary.summarise`);
without it, one table per part. ``--rows`` writes the rows whose keys
:mod:`sim.evaluate.rows` defines (``docs/reference/evaluate-rows.md``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import tyro

from sim.evaluate.config import EvaluateConfig
from store.errors import ConfigError
from store.outputs import Output, check_outputs


@dataclass
class EvaluateSimRun:
    """What this run skips, where it writes its rows and pick log, and its progress bar (the
    flags after the experiment's; a group of its own only to keep the flags' order)."""

    no_ceilings: bool = False
    """Skip labelling every candidate of every state (no ceilings, no vertical_fails_share)."""
    rows: Path | None = None
    """Append every heap's per-attempt rows to this JSON-lines file; a run given an existing file resumes it."""
    pick_log: Path | None = None
    """Also write one pick-log line (store.picklog) per attempt and arm here (appended to a log already there), each state's scene in <stem>_scenes/ beside it."""
    quiet: bool = False
    """No progress bar."""


@dataclass
class EvaluateSimArgs:
    """Empty held-out synthetic heaps: 6-DoF against 4-DoF and baselines, paired."""

    json: bool = False
    """Print one JSON object instead of the tables."""
    model: Path | None = None
    """Checkpoint folder (default: the committed models/default/)."""
    gripper: Path | None = None
    """Gripper file; default: the gripper stored with the model."""
    experiment: Annotated[EvaluateConfig, tyro.conf.arg(name="")] = field(default_factory=EvaluateConfig)
    run: Annotated[EvaluateSimRun, tyro.conf.arg(name="")] = field(default_factory=EvaluateSimRun)


def _pct(value: Any) -> str:
    return "-" if value is None else f"{value:.0%}"


def _ci(value: Any) -> str:
    return "-" if not value else f"[{value[0]:.0%}, {value[1]:.0%}]"


def _lead_ci(value: Any) -> str:
    return "" if not value else f"[{value[0] * 100:+.1f}, {value[1] * 100:+.1f}] (heaps, paired)"


def table(name: str, row: dict[str, Any]) -> list[str]:
    """The text table of one part."""
    lines = [f"{name} ({'wide' if row['wide'] else 'small'}): {row['attempts']} attempts on {row['heaps']} heaps"]
    lines.append(f"  {'arm':<10} {'success':>8} {'95% CI (heaps)':>16}")
    lines.append(f"  {'6-DoF':<10} {_pct(row.get('six_dof')):>8} {_ci(row.get('six_dof_ci')):>16}")
    lines.append(f"  {'4-DoF':<10} {_pct(row.get('four_dof')):>8} {_ci(row.get('four_dof_ci')):>16}")
    if row.get("four_dof_same") is not None:  # the 6-DoF arm's grasp straight down (the paper's 4-DoF)
        lines.append(f"  {'4-DoF same':<10} {_pct(row['four_dof_same']):>8} {_ci(row.get('four_dof_same_ci')):>16}")
    for base, b in row.get("baselines", {}).items():
        lines.append(f"  {base:<10} {_pct(b['rate']):>8} {_ci(b['ci']):>16}")
    for suffix, what in (("", "4-DoF"), ("_same", "4-DoF on the same grasp")):
        if row.get(f"lead{suffix}") is not None:
            lead, ci = row[f"lead{suffix}"], _lead_ci(row.get(f"lead{suffix}_ci"))
            lines.append(f"  6-DoF lead over {what}: {lead * 100:+.1f} points {ci}")
    d = row["discordant"]
    lines.append(f"  discordant: 6-DoF only {d['six_only']}, 4-DoF only {d['four_only']}")
    if "clearance" in row:
        c = row["clearance"]
        lines.append(
            f"  clearance: {_pct(c['parts_removed_share'])} of the parts removed, {c['picks_per_heap']} picks per heap"
        )
        if "shakes" in c:
            lines.append(
                f"  shakes: {c['shakes']} ({c['shakes_per_pick']} per pick), {c['shakes_with_four_free']} while the"
                f" 4-DoF arm had a free candidate; 4-DoF judged on {row.get('four_dof_attempts', row['attempts'])}"
                " attempts"
            )
    if "ceiling_six_dof" in row:
        lines.append(
            f"  ceilings: 6-DoF {_pct(row['ceiling_six_dof'])}, 4-DoF {_pct(row['ceiling_four_dof'])} of {row['states']}"
            f" states; vertical_fails_share {_pct(row['vertical_fails_share'])}"
        )
    if row.get("six_dof_of_ceiling") is not None:
        lines.append(
            f"  6-DoF against the ceiling of the states it attempted on ({_pct(row['ceiling_six_dof_attempted'])}):"
            f" {_pct(row['six_dof_of_ceiling'])} of it"
        )
    if "chosen_feasible" in row:
        lines.append(
            f"  the model's choice feasible with its best approach: {_pct(row['chosen_feasible'])} of attempts"
        )
    return lines


def outputs(run: EvaluateSimRun) -> list[Output | None]:
    """What the run writes (:mod:`store.outputs`): the rows and the pick log, appended to JSON Lines
    files already there, and the pick log's scene folder ``<stem>_scenes/`` beside it."""
    if run.pick_log is None:
        scenes = None
    else:
        scenes = Output("--pick-log", run.pick_log.parent / f"{run.pick_log.stem}_scenes", "folder", "into")
    return [
        None if run.rows is None else Output("--rows", run.rows, "jsonl", "append"),
        None if run.pick_log is None else Output("--pick-log", run.pick_log, "jsonl", "append"),
        scenes,
    ]


def main(argv: list[str]) -> int:
    args = tyro.cli(EvaluateSimArgs, args=argv, prog="binpick evaluate-sim")
    from model.gripper import Gripper
    from sim.evaluate import cached_model, evaluate

    run = args.run
    if run.pick_log is not None and run.pick_log.suffix != ".jsonl":
        raise ConfigError(f"--pick-log: {run.pick_log}: expected a .jsonl file")
    meshes = [Path(part) for part in args.experiment.parts if Path(part).suffix.lower() in (".stl", ".obj", ".ply")]
    check_outputs(outputs(run), inputs=[args.model, args.gripper, *meshes])
    config = dataclasses.replace(args.experiment, ceilings=not run.no_ceilings)
    if args.gripper is not None:  # after the flags are checked: loading the model takes seconds
        gripper = Gripper.load(args.gripper)
    else:
        gripper = cached_model(args.model).gripper  # the same load the heaps use (one worker)
        if gripper is None:
            raise ConfigError("the model stores no complete gripper; pass --gripper FILE")
    result = evaluate(config, gripper, args.model, progress=not run.quiet, rows_path=run.rows, pick_log=run.pick_log)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"model {result['model']}, {result['seconds']} s")
    for name, row in result["per_part"].items():
        print("\n".join(table(name, row)))
    return 0
