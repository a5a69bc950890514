"""``binpick train --stage 1|2 --data DIR [DIR ...] --out CKPT_DIR [--config paper|default] [--resume] ...``

Stage 1 builds a new network (``--widths``; crop size from the dataset), or with ``--init`` goes on
from a checkpoint's weights (fine-tuning), and trains the extractor and the quality head; a pose
decoder with an extractor of its own (``pose_features: own``) is kept as it is, with its stage-2
record, one that reads the quality path's extractor is dropped (its inputs change). Stage 2
starts from the stage-1 checkpoint (``--init``, default ``--out``), freezes the extractor and
trains the pose decoder. Both write ``CKPT_DIR/model.safetensors`` and
``model.json`` (configs, data description, held-out metrics) and a resumable per-epoch state
``CKPT_DIR/train-stage{N}.pt``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from model.train_overrides import RecipeOverrides
from store.errors import ConfigError
from store.outputs import Output, check_outputs


@dataclass
class TrainRun:
    """Where this run trains and what it prints (the flags after the recipe's; a group of its own
    only to keep the flags' order)."""

    device: str | None = None
    """Torch device (default: cuda when available, else cpu)."""
    quiet: bool = False
    """No progress bars."""


@dataclass
class TrainArgs:
    """Train the grasp CNN, one stage at a time."""

    stage: int
    """1: extractor + quality head on feasible/infeasible crops; 2: pose decoder on approach labels."""
    data: tuple[Path, ...]
    """Dataset folder(s) (meta.json, stage1/ and stage2/ shards, as `binpick dataset` writes them);
    several folders made with the same configuration are trained on together."""
    out: Path
    """Checkpoint folder to write (model.safetensors, model.json, train-stage{N}.pt)."""
    config: Literal["paper", "default"] = "default"
    """Recipe: 'paper' (SGD lr 1e-3, 30/40 epochs, batch 2/1) or 'default' (AdamW, batch 64, cosine, flips)."""
    resume: bool = False
    """Go on from CKPT_DIR/train-stage{N}.pt (same recipe) instead of starting the stage again."""
    init: Path | None = None
    """Stage 1: checkpoint to fine-tune (default: fresh weights); stage 2: checkpoint with the
    stage-1 weights (default: --out)."""
    widths: tuple[int, int, int, int] | None = None
    """Stage 1: channels of the 4 extractor stages (default: NetConfig's)."""
    recipe: Annotated[RecipeOverrides, tyro.conf.arg(name="")] = field(default_factory=RecipeOverrides)
    run: Annotated[TrainRun, tyro.conf.arg(name="")] = field(default_factory=TrainRun)


def train(args: TrainArgs, argv: list[str] | None = None) -> dict[str, Any]:
    """Run one stage and write the checkpoint; returns the checkpoint's JSON. argv: the command's
    arguments as given, for the training record (default: this process's)."""
    from model.approach import CROP_ORTHOGRAPHIC, ApproachConfig
    from model.checkpoint import Checkpoint, load_checkpoint, read_meta, save_checkpoint
    from model.crops import CropConfig
    from model.data import load_stages, read_metas
    from model.device import pick_device
    from model.net import NetConfig, build_net
    from model.train import train_stage
    from model.training_record import StageRecord
    from store.machine import machine_info

    if args.stage not in (1, 2):
        raise ConfigError(f"--stage must be 1 or 2, got {args.stage}")
    check_outputs([Output("--out", args.out, "folder", "into")], inputs=args.data)  # store.outputs' rule
    meta = read_metas(args.data)
    where = ", ".join(map(str, args.data))
    crop = CropConfig.from_dict(meta.crop)
    config = args.recipe.recipe(args.config, args.stage)
    data = load_stages(args.data, args.stage)
    if data.crop_size != crop.size_px:
        raise ConfigError(f"{where}: crops are {data.crop_size} px but meta.json says crop.size_px {crop.size_px}")
    if data.channels != crop.channels:
        raise ConfigError(
            f"{where}: crops have {data.channels} channel(s) but meta.json's crop encoding "
            f"{crop.encoding!r} has {crop.channels}"
        )
    keep_stage2 = False
    if args.stage == 1 and args.init is not None:
        if args.widths is not None:
            raise ConfigError("--widths and --init exclude each other in stage 1 (the widths are the checkpoint's)")
        net = load_checkpoint(args.init, expect_crop=crop, expect_gripper=meta.gripper).net
        previous = read_meta(args.init)
        keep_stage2 = 2 in previous.get("stages", []) and net.pose_extractor is not None
        if not keep_stage2:
            previous = {key: {k: v for k, v in previous.get(key, {}).items() if k != "stage2"}
                        for key in ("metrics", "training", "data")}  # fmt: skip
    elif args.stage == 1:
        widths = args.widths or NetConfig().widths
        net_config = NetConfig(crop_size=crop.size_px, widths=widths, in_channels=crop.channels)
        net = build_net(net_config, seed=config.seed)
        previous: dict[str, Any] = {"metrics": {}, "training": {}, "data": {}}
    else:
        init = args.init or args.out
        previous = read_meta(init)
        if 1 not in previous.get("stages", []):
            raise ConfigError(
                f"{init}: stage 2 needs a checkpoint trained in stage 1 (its stages: {previous.get('stages')})"
            )
        net = load_checkpoint(init, expect_crop=crop, expect_gripper=meta.gripper).net
    approach = ApproachConfig.from_dict(meta.approach)  # what the dataset's stage-2 targets mean
    if keep_stage2:  # the kept decoder's maps are read back as its own record says
        approach = ApproachConfig.from_dict(previous["approach"])
    if args.stage == 2:  # ... and how this decoder's maps are read back into dots
        approach = replace(approach, decode=config.decode)
    if approach.representation == CROP_ORTHOGRAPHIC:
        assert approach.px_per_m is not None
        metres_per_px: float | None = 1.0 / approach.px_per_m
    else:
        metres_per_px = crop.extent / crop.size_px if crop.scale == "metric" else None
    length = meta.gripper.get("approach_length_m")
    log = None if args.run.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    device = pick_device(args.run.device)  # CUDA when there is a GPU, else the CPU: the same code
    result = train_stage(
        net,
        data,
        config,
        state_path=args.out / f"train-stage{args.stage}.pt",
        resume=args.resume,
        device=device,
        progress=not args.run.quiet,
        metres_per_px=metres_per_px,
        length_m=length,
        log=log,
    )
    net.cpu().eval()
    key = f"stage{args.stage}"
    metrics = {**previous.get("metrics", {}), key: {**result.metrics, "split": result.split}}
    if argv is None:
        argv = sys.argv[2:] if sys.argv[1:2] == ["train"] else sys.argv[1:]
    command = "binpick train " + " ".join(argv)
    goes_on = (args.stage == 1 and args.init is not None) or (args.stage == 2 and 2 in previous.get("stages", []))
    parent = previous.get("training", {}).get(key) if goes_on else None  # the weights this run started from
    record = StageRecord.of(config, result, str(device), machine_info(), command, parent=parent)
    training = {**previous.get("training", {}), key: record.to_dict()}
    described = {"folder": where, **data.describe(), "dataset_seed": meta.seed, "dataset_parts": meta.parts}
    if args.init is not None:
        described["init"] = str(args.init)
    data_description = {**previous.get("data", {}), key: described}
    checkpoint = Checkpoint(
        net=net,
        crop=crop.to_dict(),
        gripper=meta.gripper,
        approach=approach.to_dict(),
        stages=[1] if args.stage == 1 and not keep_stage2 else [1, 2],
        data=data_description,
        training=training,
        metrics=metrics,
    )
    save_checkpoint(checkpoint, args.out)
    return checkpoint.meta()


def main(argv: list[str]) -> int:
    args = tyro.cli(TrainArgs, args=argv, prog="binpick train")
    meta = train(args, argv)
    key = f"stage{args.stage}"
    summary = {k: v for k, v in meta["metrics"][key].items() if k != "split"}
    print(json.dumps({"out": str(args.out), "stage": args.stage, "metrics": summary}, indent=2))
    return 0
