"""``binpick dataset --scenes DIR --out DIR [--gripper FILE] [--crop-size S] [--workers K]``

Turns synthetic scenes (``binpick synth`` output: scene files with ``*.gt.json`` ground truth) into
labelled crops for both training stages, in the layout :mod:`model.data` reads (see
:mod:`sim.dataset`): stage 1 feasible / infeasible, stage 2 the approach dot of feasible grasps.
Prints the counts and the crops per minute.

The flags of what the dataset holds are the domain configs' own fields, parsed into them directly:
``--max-candidates`` and ``--seed`` of :class:`model.sampling.SamplerConfig`, ``--approach-samples``
and ``--max-tilt-deg`` of :class:`sim.labels.LabelConfig` (:data:`CONFIG_FLAGS`: only these fields,
the others keep their defaults), ``--gt-candidates`` and ``--gt-in-stage1`` of
:class:`sim.dataset.GroundTruthCandidates` (all its fields). The crop flags spell a metric
:class:`model.crops.CropConfig` under other names, its extent and hole value defaulting from the
gripper and the encoding.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro
from tyro.constructors import ConstructorRegistry, StructConstructorSpec, StructFieldSpec, StructTypeInfo

from model.grippers import default_gripper_file
from model.sampling import SamplerConfig
from sim.dataset import GroundTruthCandidates
from sim.labels import LabelConfig
from store.errors import ConfigError
from store.outputs import Output, check_outputs, made_folders

DEFAULT_GRIPPER = default_gripper_file()

#: Config type -> {field: its help here}: the fields of these configs that are this command's flags
#: (tyro reads their types and defaults from the config). Named here, not marked in the configs:
#: ``binpick sample`` takes all of SamplerConfig's fields as flags, with other help.
CONFIG_FLAGS: dict[type, dict[str, str]] = {
    SamplerConfig: {
        "max_candidates": "At most this many candidates per scene.",
        "seed": "Sampler seed.",
    },
    LabelConfig: {
        "approach_samples": "Approach vectors sampled around each stroke for the stage-2 label.",
        "max_tilt_deg": "Approaches tilted further than this from straight up are never used.",
    },
}


def only_these_fields(flags: dict[type, dict[str, str]]) -> ConstructorRegistry:
    """A tyro registry under which each config type of ``flags`` is parsed from the fields named
    there alone (with that help); the config is its default with those fields replaced, so its
    own checks (``__post_init__``) run while the command line is parsed."""
    registry = ConstructorRegistry()

    @registry.struct_rule
    def some_fields(info: StructTypeInfo) -> StructConstructorSpec | None:
        helps = flags.get(info.type) if isinstance(info.type, type) else None
        if helps is None:
            return None
        types = typing.get_type_hints(info.type)
        default = info.default if isinstance(info.default, info.type) else info.type()
        fields = tuple(StructFieldSpec(name, types[name], getattr(default, name), text) for name, text in helps.items())
        return StructConstructorSpec(instantiate=functools.partial(dataclasses.replace, default), fields=fields)

    return registry


@dataclass
class DatasetRun:
    """How the run goes: worker processes, previews, which scenes, what it prints, resuming (the
    flags after the dataset's; a group of its own only to keep the flags' order)."""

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
    sampler: Annotated[SamplerConfig, tyro.conf.arg(name="")] = field(default_factory=SamplerConfig)
    labels: Annotated[LabelConfig, tyro.conf.arg(name="")] = field(default_factory=LabelConfig)
    ground_truth: Annotated[GroundTruthCandidates, tyro.conf.arg(name="")] = field(
        default_factory=GroundTruthCandidates
    )
    run: Annotated[DatasetRun, tyro.conf.arg(name="")] = field(default_factory=DatasetRun)


def parse_args(argv: list[str]) -> DatasetArgs:
    """The command line parsed; the configs' own checks raise :class:`store.errors.ConfigError`."""
    return tyro.cli(DatasetArgs, args=argv, prog="binpick dataset", registry=only_these_fields(CONFIG_FLAGS))


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    from model.crops import CropConfig, gripper_crop_extent
    from model.gripper import Gripper
    from sim.dataset import DatasetConfig, build_dataset, find_synthetic_scenes

    run = args.run
    if run.workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {run.workers}")
    for flag, value in (("--gt-candidates", args.ground_truth.gt_candidates), ("--previews", run.previews)):
        if value < 0:
            raise ConfigError(f"{flag} must be >= 0, got {value}")
    if run.limit is not None and run.limit < 1:
        raise ConfigError(f"--limit must be at least 1, got {run.limit}")
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out: {args.out} exists and is not a folder")
    if any(p.exists() and not p.is_dir() for p in args.out.parents):
        raise ConfigError(f"--out: a parent of {args.out} is not a folder")
    check_outputs([Output("--out", args.out, "folder", "empty")], inputs=[args.scenes, args.gripper])  # store.outputs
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
        sampler=args.sampler,
        labels=args.labels,
        ground_truth=args.ground_truth,
    )
    paths = find_synthetic_scenes(args.scenes)
    if run.limit is not None:
        paths = paths[: run.limit]
    try:
        with made_folders(args.out):  # a refused build leaves no folder it made
            meta = build_dataset(
                paths,
                args.out,
                config,
                workers=run.workers,
                progress=not run.quiet,
                previews=run.previews,
                resume=run.resume,
            )
    except OSError as error:
        raise ConfigError(f"--out: cannot write {args.out} ({error.strerror or error})") from None
    counts = meta["counts"]
    if run.json:
        print(json.dumps({"out": str(args.out), **counts}))
    else:
        print(
            f"{args.out}: {counts['scenes']} scenes, stage 1 {counts['stage1']} crops "
            f"({counts['stage1_feasible']} feasible), stage 2 {counts['stage2']} crops; "
            f"{counts['crops_per_min']:.0f} crops/min"
        )
    return 0
