"""``binpick export --db FILE --out DIR [--format npz|cornell] [--scene ID] [--model CKPT]``

Exports the database's labelled grasps (:mod:`annotator.export`): ``npz`` writes crops at the
model's fixed metric scale aligned to the jaw axis, with labels, candidate and scene ids, scene
hashes, operators and times, in shards and a ``manifest.json`` with provenance and sha256 (the
folder is a dataset ``binpick train --stage 1 --data DIR`` reads); ``cornell`` writes each scene's
feasible (``cpos``) and infeasible (``cneg``) grasps as Cornell rectangles. Every export is
recorded in the database's ``exports`` table.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from cli.label_flags import LabelRuleFlags
from store.errors import ConfigError
from store.outputs import Output, check_outputs


@dataclass
class ExportArgs:
    """Export labelled crops (npz) or feasible grasps (Cornell rectangles)."""

    db: Path
    """The label database."""
    out: Path
    """Folder to write (must not exist yet, or be empty)."""
    format: Literal["npz", "cornell"] = "npz"
    """npz: labelled crops + manifest; cornell: rectangle text files per scene + manifest."""
    scene: str | None = None
    """Only this scene: its id (or a unique start of it), or the path of its file."""
    model: Path | None = None
    """npz: checkpoint whose crop configuration to use (default: newest registered, else models/default/)."""
    crop_size: int | None = None
    """npz: crop side in pixels, instead of a model's (with --crop-extent-m)."""
    crop_extent_m: float | None = None
    """npz: metres the crop spans at the grasp centre, instead of a model's (with --crop-size)."""
    shard_size: int = 10000
    """npz: crops per shard file."""
    compress: bool = False
    """npz: compress the shards."""
    no_negatives: bool = False
    """cornell: write only the feasible grasps (cpos), no cneg files."""
    json: bool = False
    """Print one JSON object."""
    labels: Annotated[LabelRuleFlags, tyro.conf.arg(name="")] = field(default_factory=LabelRuleFlags)


def run(args: ExportArgs) -> dict[str, Any]:
    from annotator.export import export_cornell, export_crops
    from annotator.lineage import latest_parent
    from model.checkpoint import read_meta
    from model.crops import CropConfig
    from store.db import LabelStore

    rule = args.labels.rule()
    check_outputs(  # the one output rule (store.outputs), before the database is opened
        [Output("--out", args.out, "folder", "empty", make_parents=False)], inputs=[args.model], databases=[args.db]
    )
    with LabelStore.open(args.db, create=False) as store:
        scene = None if args.scene is None else resolve_scene(store, args.scene)
        if args.format == "cornell":
            return export_cornell(store, args.out, rule, scene, negatives=not args.no_negatives).to_dict()
        if (args.crop_size is None) != (args.crop_extent_m is None):
            raise ConfigError("--crop-size and --crop-extent-m go together")
        model_info = gripper = None
        if args.crop_size is not None and args.crop_extent_m is not None:
            if args.model is not None:
                raise ConfigError("give either --model or --crop-size/--crop-extent-m, not both")
            crop = CropConfig.version2(args.crop_size, args.crop_extent_m)
        else:
            folder = args.model or latest_parent(store)
            if folder is None:
                raise ConfigError(
                    "no model to take the crop configuration from: give --model CKPT or --crop-size N --crop-extent-m M"
                )
            from model.checkpoint import model_version

            meta = read_meta(folder)
            crop = CropConfig.from_dict(meta["crop"])
            gripper = meta["gripper"]
            model_info = {"path": str(Path(folder).resolve()), "version": model_version(Path(folder))}
        return export_crops(
            store, args.out, crop, rule, scene, gripper, model_info, args.shard_size, args.compress
        ).to_dict()


def resolve_scene(store: Any, text: str) -> str:
    """The scene id ``text`` names: an id, a unique start of one, or the path of a scene file."""
    from store.db import NotFoundError

    records = store.scenes()
    if any(r.scene_id == text for r in records):
        return text
    by_prefix = [r.scene_id for r in records if r.scene_id.startswith(text)]
    if len(by_prefix) == 1:
        return by_prefix[0]
    path = Path(text).resolve()
    by_path = [r.scene_id for r in records if Path(r.path).resolve() == path]
    if len(by_path) == 1:
        return by_path[0]
    if len(by_prefix) + len(by_path) > 1:
        raise NotFoundError(
            f"--scene {text!r} names {len(by_prefix) + len(by_path)} scenes of {store.path}; give more of the id"
        )
    raise NotFoundError(f"--scene {text!r}: no such scene id or scene file in {store.path}")


def main(argv: list[str]) -> int:
    args = tyro.cli(ExportArgs, args=argv, prog="binpick export")
    summary = run(args)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        files = ", ".join(f["path"] for f in summary["files"][:4]) + (" ..." if len(summary["files"]) > 4 else "")
        print(
            f"{summary['count']} labelled grasps -> {summary['out']} ({files}); manifest sha256 {summary['manifest_sha256']}"
        )
    return 0
