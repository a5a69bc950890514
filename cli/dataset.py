"""``binpick dataset --scenes DIR --out DIR [--gripper FILE] [--crop-size S] [--workers K]``

Turns synthetic scenes (``binpick synth`` output: scene files with ``*.gt.json`` ground truth) into
labelled crops for both training stages, in the layout :mod:`model.data` reads (see
:mod:`sim.dataset`): stage 1 feasible / infeasible, stage 2 the approach dot of feasible grasps.
Prints the counts and the crops per minute.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from model.grippers import default_gripper_file
from store.errors import ConfigError

DEFAULT_GRIPPER = default_gripper_file()


@dataclass
class DatasetArgs:
    """Turn synthetic scenes into labelled crops for both training stages."""

    scenes: Path
    """Folder of synthetic scenes (searched recursively for *.gt.json)."""
    out: Path
    """New dataset folder (meta.json, stage1/, stage2/)."""
    gripper: Path = DEFAULT_GRIPPER
    """Gripper file (TOML or JSON)."""
    crop_size: int = 64
    """Crop size S in pixels."""
    crop_extent_m: float | None = None
    """Metres the crop spans at the grasp centre (default: 2 x the gripper's largest opening, so that
    approach dots tilted by up to about 30 degrees fall inside the crop)."""
    depth_range_m: float = 0.05
    """Height above / below the grasp centre that maps to +1 / -1 in a crop."""
    encoding: Literal["height", "height+validity"] = "height+validity"
    """Crop channels: the height alone (version 1) or the height and the valid share of depth (model.crops)."""
    antialias: bool = True
    """Average depth over the image pixels each crop pixel covers before sampling (area filter)."""
    hole_value: float | None = None
    """Height value of pixels without depth (default: 0 with the validity channel, -1 without)."""
    max_candidates: int = 2000
    """At most this many candidates per scene."""
    seed: int = 0
    """Sampler seed."""
    approach_samples: int = 36
    """Approach vectors sampled around each stroke for the stage-2 label."""
    max_tilt_deg: float = 60.0
    """Approaches tilted further than this from straight up are never used."""
    gt_candidates: int = 300
    """Extra candidates per scene from antipodal grasps sampled on the part's mesh (stage 2; 0 = none)."""
    gt_in_stage1: bool = False
    """Put those extra candidates into stage 1 as well (by default stage 1 holds the sampler's only)."""
    workers: int = 1
    """Worker processes."""
    previews: int = 0
    """Draw the labels of the first N scenes into OUT/previews/<scene>.png (to check them by eye)."""
    limit: int | None = None
    """Use only the first N scenes."""
    json: bool = False
    """Print meta.json's counts as JSON."""
    quiet: bool = False
    """No progress bar."""
    resume: bool = False
    """Work in a hidden partial folder beside --out, saved every 32 scenes; a stopped run started again
    with the same arguments goes on where it stopped."""


def main(argv: list[str]) -> int:
    args = tyro.cli(DatasetArgs, args=argv, prog="binpick dataset")
    from model.crops import CropConfig, gripper_crop_extent
    from model.gripper import Gripper
    from model.sampling import SamplerConfig
    from sim.dataset import DatasetConfig, build_dataset, find_synthetic_scenes
    from sim.labels import LabelConfig

    if args.workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {args.workers}")
    for flag, value in (("--gt-candidates", args.gt_candidates), ("--previews", args.previews)):
        if value < 0:
            raise ConfigError(f"{flag} must be >= 0, got {value}")
    if args.limit is not None and args.limit < 1:
        raise ConfigError(f"--limit must be at least 1, got {args.limit}")
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out: {args.out} exists and is not a folder")
    if any(p.exists() and not p.is_dir() for p in args.out.parents):
        raise ConfigError(f"--out: a parent of {args.out} is not a folder")
    gripper = Gripper.load(args.gripper)
    extent = args.crop_extent_m if args.crop_extent_m is not None else gripper_crop_extent(gripper.opening_max_m)
    config = DatasetConfig(
        crop=CropConfig(
            size_px=args.crop_size,
            extent=extent,
            scale="metric",
            depth_range_m=args.depth_range_m,
            invalid_value=args.hole_value
            if args.hole_value is not None
            else (-1.0 if args.encoding == "height" else 0.0),
            encoding=args.encoding,
            antialias=args.antialias,
        ),
        gripper=gripper,
        sampler=SamplerConfig(max_candidates=args.max_candidates, seed=args.seed),
        labels=LabelConfig(approach_samples=args.approach_samples, max_tilt_deg=args.max_tilt_deg),
        gt_candidates=args.gt_candidates,
        gt_in_stage1=args.gt_in_stage1,
    )
    paths = find_synthetic_scenes(args.scenes)
    if args.limit is not None:
        paths = paths[: args.limit]
    try:
        meta = build_dataset(
            paths,
            args.out,
            config,
            workers=args.workers,
            progress=not args.quiet,
            previews=args.previews,
            resume=args.resume,
        )
    except OSError as error:
        raise ConfigError(f"--out: cannot write {args.out} ({error.strerror or error})") from None
    counts = meta["counts"]
    if args.json:
        print(json.dumps({"out": str(args.out), **counts}))
    else:
        print(
            f"{args.out}: {counts['scenes']} scenes, stage 1 {counts['stage1']} crops "
            f"({counts['stage1_feasible']} feasible), stage 2 {counts['stage2']} crops; "
            f"{counts['crops_per_min']:.0f} crops/min"
        )
    return 0
