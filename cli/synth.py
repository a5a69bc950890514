"""``binpick synth --out DIR --part NAME|MESH [...] --scenes N --seed S [--workers K]``

Synthetic Ensenso-like bins: heaps of 20-25 copies of a part dropped into a bin (MuJoCo), captured
by a simulated Ensenso N35 (ray casting, stereo shadow, depth noise, holes). Each scene is written
as ``DIR/<part>-<index>.tif`` (point map, millimetres) + ``_calib.json`` + ``_left.png``, with its
ground truth in ``<part>-<index>.gt.json`` and the part mesh in ``<part>.gt.ply``. The same seed gives
the same scenes, whatever ``--workers``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from sim.heap import HeapConfig
from sim.synth import ViewConfig
from store.errors import ConfigError
from store.outputs import Output, OutputError, check_outputs


@dataclass
class BinOverrides:
    """The bin's size where it differs from ``sim.bin.STANDARD_BIN``."""

    bin_length_m: float | None = None
    """Inside length of the bin (default 0.40)."""
    bin_width_m: float | None = None
    """Inside width of the bin (default 0.30)."""
    base_rise_m: float | None = None
    """How far the bin floor rises from its centre to the walls (default 0.025; 0 = flat)."""


@dataclass
class SynthOutput:
    """What is written besides the scenes, and what is printed."""

    telecentric_pixel_m: float | None = None
    """Also write a telecentric top view of each capture (<stem>_top.tif, Ensenso RenderPointMap style)
    with this pixel size in metres (e.g. 0.0005)."""
    json: bool = False
    """Print a JSON summary instead of a line per part."""
    quiet: bool = False
    """No progress bar."""
    resume: bool = False
    """Skip scenes already written (their ground-truth sidecar, written last, exists): a stopped run
    given the same arguments goes on where it stopped, with the same scenes."""


@dataclass
class SynthArgs:
    """Generate synthetic Ensenso-like bins with ground truth."""

    out: Path
    """Folder to write the scenes into (created if missing; scenes already there are never replaced)."""
    part: list[str] = field(default_factory=list)
    """Part(s): tee, bracket, flange, channel, or a mesh file (.stl/.obj/.ply, needs --units)."""
    scenes: int = 1
    """Scenes per part."""
    seed: int = 0
    """Base seed: scene i of a part draws from (seed, part, i)."""
    workers: int = 1
    """Worker processes."""
    units: str | None = None
    """Length unit of mesh files: m, cm, mm or in."""
    start_index: int = 0
    """Index of the first scene (to add scenes to a folder without overwriting)."""
    camera: str = "ensenso-n35-150457"
    """Camera preset (intrinsics, baseline and artefacts)."""
    # the domain configs parsed directly, flattened (--count-min, --distance-m, ...); the groups
    # after them keep the flags in their order
    heap: Annotated[HeapConfig, tyro.conf.arg(name="")] = field(default_factory=HeapConfig)
    view: Annotated[ViewConfig, tyro.conf.arg(name="")] = field(default_factory=ViewConfig)
    bin: Annotated[BinOverrides, tyro.conf.arg(name="")] = field(default_factory=BinOverrides)
    output: Annotated[SynthOutput, tyro.conf.arg(name="")] = field(default_factory=SynthOutput)


def build_jobs(args: SynthArgs) -> list:
    from sim.bin import STANDARD_BIN
    from sim.camera import get_camera
    from sim.parts import MESH_UNITS, PROCEDURAL
    from sim.synth import SynthJob, part_seed

    if not args.part:
        raise ConfigError(f"--part: give at least one of {', '.join(PROCEDURAL)} or a mesh file")
    if args.scenes < 1:
        raise ConfigError(f"--scenes must be at least 1, got {args.scenes}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {args.workers}")
    telecentric = args.output.telecentric_pixel_m
    if telecentric is not None and not telecentric > 0:
        raise ConfigError(f"--telecentric-pixel-m must be positive, got {telecentric}")
    if args.start_index < 0:
        raise ConfigError(f"--start-index must be >= 0, got {args.start_index}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    if args.units is not None and args.units not in MESH_UNITS:
        raise ConfigError(f"--units: expected one of {', '.join(MESH_UNITS)}, got {args.units!r}")
    camera = get_camera(args.camera)
    overrides = {
        "inner_length_m": args.bin.bin_length_m,
        "inner_width_m": args.bin.bin_width_m,
        "base_rise_m": args.bin.base_rise_m,
    }
    bin_config = dataclasses.replace(STANDARD_BIN, **{k: v for k, v in overrides.items() if v is not None})
    heap, view = args.heap, args.view
    jobs = []
    for spec in args.part:  # a few parts
        is_mesh = spec not in PROCEDURAL
        if is_mesh and Path(spec).suffix.lower() not in (".stl", ".obj", ".ply"):
            raise ConfigError(f"--part: {spec!r} is neither a part ({', '.join(PROCEDURAL)}) nor a .stl/.obj/.ply mesh")
        if is_mesh and args.units is None:
            raise ConfigError(f"--part {spec}: a mesh file needs --units ({', '.join(MESH_UNITS)})")
        units = args.units or "m"
        name = Path(spec).stem if is_mesh else spec
        if is_mesh:
            from sim.parts import get_part

            get_part(spec, units)  # fail here, with one clear line, before any worker starts
        seed = part_seed(args.seed, name)
        for index in range(args.start_index, args.start_index + args.scenes):
            path = args.out / f"{name}-{index:05d}.tif"
            jobs.append(SynthJob(spec, units, bin_config, heap, camera, view, seed, index, path, telecentric))
    return jobs


def pending_jobs(jobs: list) -> list:
    """The jobs whose scene is not written yet (no ground-truth sidecar beside its file)."""
    from sim.ground_truth import gt_path_for

    return [job for job in jobs if not gt_path_for(job.path).is_file()]


def check_out(args: SynthArgs) -> None:
    """The one output rule (:mod:`store.outputs`) for --out, before a mesh is read: a folder, never
    a mesh given as --part."""
    meshes = [Path(spec) for spec in args.part if Path(spec).suffix.lower() in (".stl", ".obj", ".ply")]
    check_outputs([Output("--out", args.out, "folder", "into")], inputs=meshes)


def check_scenes(args: SynthArgs, jobs: list) -> None:
    """Without --resume, refuse when a scene a job writes is already there: synth never replaces a
    scene (a --start-index past them adds scenes beside them, --resume goes on where a run stopped)."""
    from sim.ground_truth import gt_path_for

    if args.output.resume:
        return
    taken = [job.path for job in jobs if job.path.exists() or gt_path_for(job.path).exists()]
    if taken:
        raise OutputError(
            f"--out: {taken[0]} exists ({len(taken)} of the {len(jobs)} scenes are there); synth never replaces a"
            " scene: give a --start-index past them, another --out, or --resume"
        )


def prepare_out(out: Path) -> None:
    """Create ``out`` (and its parents) or raise a one-line :class:`ConfigError` saying why not."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"--out: cannot create {out} ({error.strerror or error})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(f"--out: {out} is not writable")


def main(argv: list[str]) -> int:
    args = tyro.cli(SynthArgs, args=argv, prog="binpick synth")
    from sim.synth import run_jobs

    check_out(args)
    jobs = build_jobs(args)
    check_scenes(args, jobs)
    prepare_out(args.out)
    if args.output.resume:
        jobs = pending_jobs(jobs)
    try:
        results = run_jobs(jobs, args.workers, progress=not args.output.quiet)
    except OSError as error:
        raise ConfigError(f"--out: cannot write into {args.out} ({error.strerror or error})") from None
    if args.output.json:
        print(json.dumps({"out": str(args.out), "scenes": results}))
    else:
        for r in results:
            s = r["seconds"]
            print(
                f"{r['path']}: {r['parts_in_bin']} parts in the bin ({r['dropped']} dropped), "
                f"valid {r['valid_fraction']:.0%}, {s['total_s']:.1f} s"
            )
    sys.stdout.flush()
    return 0
