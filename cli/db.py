"""``binpick db init|stats|relink|import-labels|export-labels|label-from-ground-truth --db FILE``: the label database.

- ``init``: create the database (or bring an older one up to date) and print its schema version.
- ``stats [--json] [--target N]``: scenes, candidates, label events by source and operator,
  labelled candidates, disagreements and progress towards the target (default 24,000).
- ``relink DIR``: find moved scene files under DIR by content hash and record their new paths.
- ``import-labels FILE``: append the label events of a JSON Lines file (``-``: stdin), all or
  nothing; a bad line is reported as ``FILE:LINE: problem`` and nothing is written.
- ``export-labels FILE [--operator NAME] [--scene-id ID]``: write the effective label events as
  JSON Lines (``-``: stdout).
- ``label-from-ground-truth SCENES...``: register synthetic scenes with the app's sampler and
  gripper and label every candidate from the ground-truth sidecar (source ``synthetic``,
  operator ``ground-truth``), optionally with planted label errors (:mod:`sim.ground_truth_labels`).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

from store.db import LabelStore
from store.errors import ConfigError, NotFoundError, printable
from store.outputs import Output, check_outputs, leave_no_database, scene_inputs


@dataclass
class Init:
    """Create the database, or apply pending schema migrations to an existing one."""

    db: Path
    """The database file."""


@dataclass
class Stats:
    """Counts of scenes, candidates and labels, and progress towards a target."""

    db: Path
    """The database file."""
    json: bool = False
    """Print one JSON object instead of a table."""
    target: int = 24000
    """Labelled candidates wanted (the paper's stage-1 set has 24,000)."""


@dataclass
class Relink:
    """Find moved scene files under a folder by their content hash."""

    directory: tyro.conf.Positional[Path]
    """The folder to search (recursively)."""
    db: Path
    """The database file."""


@dataclass
class ImportLabels:
    """Append label events from a JSON Lines file, all or nothing."""

    file: tyro.conf.Positional[Path]
    """The JSON Lines file; - for standard input / output."""
    db: Path
    """The database file."""
    dry_run: bool = False
    """Check every line and count what would be imported, but write nothing."""


@dataclass
class ExportLabels:
    """Write the effective label events as JSON Lines."""

    file: tyro.conf.Positional[Path]
    """The JSON Lines file (an export already there is replaced); - for standard output."""
    db: Path
    """The database file."""
    operator: str | None = None
    """Only this operator's labels."""
    scene_id: str | None = None
    """Only labels of candidates of this scene."""


@dataclass
class LabelFromGroundTruth:
    """Label the candidates of synthetic scenes from their ground truth (source synthetic, operator ground-truth)."""

    scenes: tyro.conf.Positional[list[Path]]
    """Synthetic scene files (with a <stem>.gt.json sidecar) or folders holding them (searched)."""
    db: Path
    """The database file (created when missing)."""
    gripper: Path | None = None
    """The gripper file (default: the app's, model/grippers/default.toml)."""
    flip_rate: float = 0.0
    """Planted label errors: flip each label of the --flip-where stratum with this probability."""
    flip_where: str = "any"
    """Stratum whose labels are flipped: any, a ground-truth reason (feasible, no_touch, not_one_part,
    contact_off_part, not_antipodal, width, occluded, collision) or a report cause (missing_depth,
    near_border, touching_neighbours, tilted_surface, width_near_limit)."""
    seed: int = 0
    """Seed of the planted errors (the same seed flips the same candidates)."""
    json: bool = False
    """Print one JSON object (with the flipped candidate ids) instead of a line per scene."""


SUBCOMMANDS = {
    "init": Init,
    "stats": Stats,
    "relink": Relink,
    "import-labels": ImportLabels,
    "export-labels": ExportLabels,
    "label-from-ground-truth": LabelFromGroundTruth,
}


def _table(stats: dict, prefix: str = "") -> list[str]:
    lines = []
    for key, value in stats.items():
        if isinstance(value, dict) and value:
            lines += _table(value, prefix=f"{prefix}{key}.")
        else:
            lines.append(f"{prefix + key:<32} {value if value != {} else '-'}")
    return lines


def check_paths(args: object) -> None:
    """The one output rule (:mod:`store.outputs`) for the subcommand's files, before anything is read."""
    if isinstance(args, Init):
        check_outputs([Output("--db", args.db, "database", "update")])
    elif isinstance(args, ImportLabels):
        check_outputs([Output("--db", args.db, "database", "update")], inputs=[args.file])
    elif isinstance(args, ExportLabels):
        check_outputs([Output("FILE", args.file, "jsonl", "replace")], databases=[args.db])
    elif isinstance(args, LabelFromGroundTruth):
        inputs = [*scene_inputs(args.scenes, search=True), args.gripper]
        check_outputs([Output("--db", args.db, "database", "update")], inputs=inputs)


def run(args: object) -> int:
    """Execute one parsed subcommand."""
    check_paths(args)
    if isinstance(args, Init):
        with LabelStore.open(args.db, init_empty=True) as store:
            print(f"{args.db}: schema version {store.schema_version} (of {store.latest_schema_version()})")
        return 0
    if isinstance(args, Stats):
        if args.target <= 0:
            raise ConfigError(f"--target: must be a positive number of labelled candidates, got {args.target}")
        with LabelStore.open(args.db, create=False) as store:
            stats = store.stats(target=args.target)
        print(json.dumps(stats) if args.json else "\n".join(_table(stats)))
        return 0
    if isinstance(args, Relink):
        with LabelStore.open(args.db, create=False) as store:
            for result in store.relink(args.directory):
                print(f"relinked {result.scene_id}: {result.old_path} -> {result.new_path}")
            missing = store.missing_scenes()
        for scene in missing:
            print(printable(f"still missing {scene.scene_id}: {scene.path}"), file=sys.stderr)
        return 0
    if isinstance(args, ImportLabels):
        with LabelStore.open(args.db, create=False) as store:
            if str(args.file) == "-":
                result = store.import_labels(
                    getattr(sys.stdin, "buffer", sys.stdin), name="<stdin>", dry_run=args.dry_run
                )
            else:
                result = store.import_labels(args.file, dry_run=args.dry_run)
        verb = "would import" if args.dry_run else "imported"
        print(f"{result.source}: {verb} {result.imported} label events ({result.duplicates} already present)")
        return 0
    if isinstance(args, ExportLabels):
        with LabelStore.open(args.db, create=False) as store:
            if str(args.file) == "-":
                for line in store.label_lines(operator=args.operator, scene_id=args.scene_id):
                    print(line)
                return 0
            record = store.export_labels(args.file, operator=args.operator, scene_id=args.scene_id)
        print(f"{record.path}: exported {record.count} label events (sha256 {record.sha256[:16]}...)")
        return 0
    if isinstance(args, LabelFromGroundTruth):
        summary = label_from_ground_truth(args)
        if args.json:
            print(json.dumps(summary))
        else:
            for scene in summary["scenes"]:
                print(
                    f"{scene['path']}: {scene['candidates']} candidates labelled ({scene['feasible']} feasible, "
                    f"{scene['flipped']} flipped)"
                )
            print(
                f"{summary['database']}: {summary['label_events']} label events by {summary['operator']} "
                f"(source {summary['source']}), {summary['flipped']} flipped"
            )
        return 0
    raise AssertionError(f"unhandled subcommand {args!r}")


def synthetic_scene_files(paths: list[Path]) -> list[Path]:
    """The scene files of ``paths``: files as given, folders searched for scenes with ground truth."""
    from sim.dataset import find_synthetic_scenes
    from sim.ground_truth import gt_path_for

    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            files += find_synthetic_scenes(path)
        elif not path.exists():
            raise NotFoundError(f"{path}: no such file or folder")
        elif not gt_path_for(path).is_file():
            raise ConfigError(f"{path}: no ground-truth sidecar {gt_path_for(path).name} (not a synthetic scene)")
        else:
            files.append(path)
    return files


def label_from_ground_truth(args: LabelFromGroundTruth) -> dict:
    """Run ``label-from-ground-truth``: every scene is labelled in memory before the database is opened."""
    from annotator.factory import make_reader, make_sampler
    from cli.scene_args import SceneArgs
    from cli.serve import DEFAULT_GRIPPER
    from model.gripper import Gripper
    from sim.ground_truth_labels import FlipConfig, label_scenes
    from sim.ground_truth_labels import label_from_ground_truth as write

    flips = FlipConfig(rate=args.flip_rate, where=args.flip_where, seed=args.seed)
    if args.flip_where != "any" and args.flip_rate == 0.0:
        raise ConfigError(f"--flip-where {args.flip_where}: give --flip-rate R (> 0) as well")
    if args.db.exists() and not args.db.is_file():
        raise ConfigError(f"--db {args.db}: not a file")
    if not args.scenes:
        raise ConfigError("give the synthetic scenes to label (files or folders)")
    files = synthetic_scene_files(args.scenes)
    gripper = Gripper.load(args.gripper or DEFAULT_GRIPPER)
    reader, sampler = make_reader(SceneArgs().read_options()), make_sampler(gripper)
    log = None if args.json else (lambda line: print(printable(line), file=sys.stderr))
    results = label_scenes(files, reader, sampler, gripper, flips, log=log)
    with leave_no_database(args.db), LabelStore.open(args.db) as store:
        return write(store, results, flips)


def main(argv: list[str]) -> int:
    args = tyro.extras.subcommand_cli_from_dict(SUBCOMMANDS, prog="binpick db", args=argv)
    return run(args)
