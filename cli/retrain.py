"""``binpick retrain --db FILE [--parent CKPT | --scratch --gripper FILE] --out DIR [--epochs N] [--json]``

Retrains the CNN's first stage (feature extractor + quality head) from the database's current
labels (:mod:`annotator.retrain`): crops cut with the parent's crop configuration, train /
validation split by scene, fine-tuned from ``--parent`` (default: the newest model registered in
the database, else the committed default model) or from fresh weights (``--scratch``). Writes the
checkpoint folder ``--out``, registers it in the database's ``models`` table with its parent and
stores its scores of every candidate as predictions of the new version.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from annotator.retrain_recipe import RetrainRecipe
from cli.label_flags import LabelRuleFlags
from store.errors import ConfigError
from store.outputs import Output, check_outputs


@dataclass
class RetrainRun:
    """Where this run trains, how it scores and what it prints (the flags after the label rule's;
    a group of its own only to keep the flags' order)."""

    device: str | None = None
    """Torch device (default: cuda when available, else cpu)."""
    nproc: int = 1
    """Training processes on this machine (PyTorch DistributedDataParallel: gloo on CPU, NCCL with
    one GPU per process); the split, seed and steps are those of one process. Several machines:
    run 'torchrun ... -m cli.main retrain ...' (docs in the README)."""
    no_score: bool = False
    """Do not store the new model's scores of every candidate."""
    json: bool = False
    """Print one JSON object."""
    quiet: bool = False
    """No per-epoch lines on stderr."""


@dataclass
class RetrainArgs:
    """Retrain stage 1 (extractor + quality head) from the database's labels."""

    db: Path
    """The label database."""
    out: Path
    """New checkpoint folder (must not exist yet, or be empty)."""
    parent: Path | None = None
    """Checkpoint to fine-tune (default: the newest registered model, else models/default/)."""
    scratch: bool = False
    """Train fresh weights instead of fine-tuning (needs --gripper)."""
    gripper: Path | None = None
    """--scratch: gripper file (TOML/JSON) the model is for."""
    crop_size: int = 48
    """--scratch: crop side, pixels (a multiple of 8)."""
    crop_extent_m: float | None = None
    """--scratch: metres the crop spans at the grasp centre (default 2 x the gripper's largest opening)."""
    widths: tuple[int, int, int, int] | None = None
    """--scratch: channels of the 4 extractor stages."""
    recipe: Annotated[RetrainRecipe, tyro.conf.arg(name="")] = field(default_factory=RetrainRecipe)
    labels: Annotated[LabelRuleFlags, tyro.conf.arg(name="")] = field(default_factory=LabelRuleFlags)
    run: Annotated[RetrainRun, tyro.conf.arg(name="")] = field(default_factory=RetrainRun)


def run(args: RetrainArgs) -> dict:
    from annotator.lineage import latest_parent
    from annotator.retrain import RetrainConfig, retrain, stderr_log
    from model.crops import CropConfig, gripper_crop_extent
    from model.gripper import Gripper
    from store.db import LabelStore

    if args.scratch and args.parent is not None:
        raise ConfigError("--scratch and --parent exclude each other")
    check_outputs(  # the one output rule (store.outputs), before anything is read
        [Output("--out", args.out, "folder", "empty")], inputs=[args.parent, args.gripper], databases=[args.db]
    )
    crop = gripper = None
    if args.scratch:
        if args.gripper is None:
            raise ConfigError("--scratch needs --gripper FILE (the gripper the new model is for)")
        gripper = Gripper.load(args.gripper)
        extent = args.crop_extent_m or gripper_crop_extent(gripper.opening_max_m)
        crop = CropConfig(size_px=args.crop_size, extent=float(extent), scale="metric")
    run = args.run
    config = RetrainConfig(
        train=args.recipe.train_config(args.scratch),
        device=run.device,
        nproc=run.nproc,
        labels=args.labels.rule(),
        scratch=args.scratch,
        crop=crop,
        gripper=gripper,
        widths=args.widths,
        score_all=not run.no_score,
        progress=not run.quiet and not run.json,
    )
    log = None if run.quiet else stderr_log
    with LabelStore.open(args.db, create=False) as store:
        parent = args.parent
        if parent is None and not args.scratch:
            parent = latest_parent(store)
            if parent is None:
                raise ConfigError(
                    f"{args.db}: no parent model (none registered, no models/default/); give --parent CKPT "
                    "or --scratch --gripper FILE"
                )
            if log:
                log = first_saying(f"fine-tuning {parent}", log)
        result = retrain(store, args.out, parent, config, log=log)
    return result.to_dict()


def first_saying(line: str, log: Callable[[str], None]) -> Callable[[str], None]:
    """``log`` that writes ``line`` before its first line: a retrain refused before it logs
    anything prints its one error line alone."""
    pending = [line]

    def say(text: str) -> None:
        while pending:
            log(pending.pop())
        log(text)

    return say


def _text(summary: dict) -> str:
    m, labels, split = summary["metrics"], summary["labels"], summary["split"]

    def num(key: str) -> str:
        value = m.get(key)
        return "n/a" if value is None else f"{value:.3f}"

    lines = [
        f"model {summary['version']} (parent {summary['parent_version'] or 'none'}) -> {summary['checkpoint']}",
        f"labels: {labels['labelled']} ({labels['feasible']} feasible, {labels['infeasible']} infeasible) "
        f"from {labels['scenes']} scenes; left out: "
        + ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in labels["left_out"].items()),
        f"split by scene: {split['train_scenes']} training, {split['validation_scenes']} validation scenes "
        f"({split['validation']['crops']} held-out crops)",
        f"held out: AP {num('average_precision')}  ROC-AUC {num('roc_auc')}  accuracy@0.5 {num('accuracy_at_0_5')}"
        f"  ECE {num('expected_calibration_error')}",
        f"predictions stored: {summary['predictions']}"
        + (f" (scenes not found: {len(summary['skipped_scenes'])})" if summary["skipped_scenes"] else ""),
        "seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in summary["seconds"].items()),
    ]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    args = tyro.cli(RetrainArgs, args=argv, prog="binpick retrain")
    summary = run(args)
    print(json.dumps(summary, indent=2) if args.run.json else _text(summary))
    return 0
