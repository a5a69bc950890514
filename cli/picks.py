"""``binpick picks import|stats --db FILE``: robot pick logs (:mod:`store.picklog`) in the database.

- ``import LOG.jsonl [--json] [--skip-bad]``: all or nothing by default (a bad line: exit status
  2, nothing written, every bad line named by number); with ``--skip-bad`` the good lines are
  imported, the bad ones listed on stderr, exit status 1. A logged pose is matched to the nearest
  candidate within ``--position-tolerance-m`` and ``--angle-tolerance-deg``, else a candidate of
  source ``pick`` is made for it; a re-import adds nothing. Scenes not yet in the database are
  read and sampled as ``binpick serve`` does (``--gripper``, default ``model/grippers/default.toml``).
  ``--json`` prints ``{"imported", "matched", "created", "skipped": [{"line", "error"}],
  "duplicates", "scenes_added", "log"}``.
- ``stats [--json]``: success rate overall and by failure cause, scene, part (the log's ``part``
  key), model version and approach mode, and the operators' agreement with the robot.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

from store.db import LabelStore
from store.errors import printable
from store.outputs import Output, check_outputs, leave_no_database


@dataclass
class Import:
    """Import a pick log (JSON Lines): attempts, their scenes and the robot's labels."""

    log: tyro.conf.Positional[Path]
    """The pick log (one attempt per line)."""
    db: Path
    """The database file (created when missing)."""
    json: bool = False
    """Print one JSON object."""
    skip_bad: bool = False
    """Import the good lines and list the bad ones (exit status 1) instead of refusing the log."""
    position_tolerance_m: float = 0.005
    """A logged pose matches a candidate whose centre lies this close (metres)..."""
    angle_tolerance_deg: float = 15.0
    """...and whose closing axis lies within this angle (degrees, either sign)."""
    gripper: Path | None = None
    """The gripper file for sampling new scenes (default: the app's, model/grippers/default.toml)."""


@dataclass
class Stats:
    """Success rates of the imported attempts."""

    db: Path
    """The database file."""
    json: bool = False
    """Print one JSON object instead of a table."""


SUBCOMMANDS = {"import": Import, "stats": Stats}


def import_log(args: Import):
    """Run ``picks import``; returns the :class:`annotator.picks.PickImport`."""
    from annotator.factory import make_reader, make_sampler
    from annotator.pick_match import MatchConfig
    from annotator.picks import PickLogImporter
    from cli.scene_args import SceneArgs
    from cli.serve import DEFAULT_GRIPPER
    from model.gripper import Gripper

    check_outputs([Output("--db", args.db, "database", "update")], inputs=[args.log, args.gripper])
    match = MatchConfig(position_m=args.position_tolerance_m, angle_deg=args.angle_tolerance_deg)
    gripper = Gripper.load(args.gripper or DEFAULT_GRIPPER)
    reader, sampler = make_reader(SceneArgs().read_options()), make_sampler(gripper)
    # a refused import leaves no database, companion or folder behind that it made
    with leave_no_database(args.db), LabelStore.open(args.db) as store:
        return PickLogImporter(store, reader, sampler, gripper, match).run(args.log, skip_bad=args.skip_bad)


def _stats_table(stats: dict, agreement: dict) -> list[str]:
    def pct(rate: float | None) -> str:
        return "-" if rate is None else f"{100 * rate:.0f} %"

    lines = [f"attempts {stats['attempts']}, successes {stats['successes']} ({pct(stats['rate'])})"]
    if stats["by_cause"]:
        lines.append("failures by cause: " + ", ".join(f"{c} {v['failures']}" for c, v in stats["by_cause"].items()))
    for key, title in (
        ("by_scene", "scene"),
        ("by_part", "part"),
        ("by_model_version", "model"),
        ("by_approach", "approach"),
    ):
        for name, v in stats[key].items():
            shown = Path(name).name if key == "by_scene" else name
            lines.append(printable(f"  {title} {shown}: {v['successes']}/{v['attempts']} ({pct(v['rate'])})"))
    lines.append(
        f"operators vs robot: {agreement['agreeing']} of {agreement['candidates']} candidates agree"
        f" ({pct(agreement['fraction'])})"
    )
    return lines


def main(argv: list[str]) -> int:
    args = tyro.extras.subcommand_cli_from_dict(SUBCOMMANDS, prog="binpick picks", args=argv)
    if isinstance(args, Import):
        result = import_log(args)
        if args.json:
            print(json.dumps(result.to_json()))
        else:
            print(
                printable(
                    f"{result.log}: imported {result.imported} attempts ({result.matched} on sampled candidates,"
                    f" {result.created} candidates made from poses), {result.duplicates} already present,"
                    f" {result.scenes_added} scene(s) added, {len(result.skipped)} bad line(s) skipped"
                )
            )
        for error in result.skipped:
            print(printable(f"binpick picks import: skipped {error}"), file=sys.stderr)
        return 1 if result.skipped else 0
    assert isinstance(args, Stats)
    with LabelStore.open(args.db, create=False) as store:
        stats, agreement = store.pick_stats(), store.robot_agreement()
    print(
        json.dumps({**stats, "robot_agreement": agreement}) if args.json else "\n".join(_stats_table(stats, agreement))
    )
    return 0
