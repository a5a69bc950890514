"""One synthetic scene end to end: heap, camera pose, ground-truth render, stereo artefacts, files.

Seeds: scene ``index`` of part ``P`` in a run with base seed ``S`` draws everything (heap, camera
tilt, noise, holes) from ``numpy.random.SeedSequence([part_seed(S, P), index])``, so a scene does not
depend on how many workers made the run, in which order, or which other parts were in it.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from sim.bin import BinConfig
from sim.camera import StereoCameraConfig
from sim.ground_truth import GroundTruth, gt_path_for, write_ground_truth
from sim.heap import Heap, HeapConfig, simulate_heap
from sim.parts import Part
from sim.render import (
    GroundTruthImage,
    SceneGeometry,
    StereoImage,
    render_ground_truth,
    simulate_stereo,
    telecentric_top_view,
)
from sim.workers import map_in_processes
from store.candidates import hash_str64
from store.errors import ConfigError
from store.scene import Scene, SceneSource, sha256_arrays


@dataclass(frozen=True)
class ViewConfig:
    """Where the camera is: ``distance_m`` from the floor's centre along the view axis, which
    looks straight down, tilted by up to ``tilt_max_deg`` about a random horizontal axis. The floor
    centre is put at the middle of the region both stereo cameras see."""

    distance_m: float = 0.75
    """Camera distance above the bin floor's centre, metres."""
    tilt_max_deg: float = 4.0
    """Largest random camera tilt from straight down, degrees."""

    def __post_init__(self) -> None:
        if not self.distance_m > 0:
            raise ConfigError(f"view: distance_m must be positive, got {self.distance_m!r}")
        if not 0 <= self.tilt_max_deg < 45:
            raise ConfigError(f"view: tilt_max_deg must be in [0, 45), got {self.tilt_max_deg!r}")


def stereo_centre_pixel(camera: StereoCameraConfig, depth_m: float) -> tuple[float, float]:
    """(u, v) of the middle of the columns both cameras see at ``depth_m``."""
    c, z = camera.left, depth_m
    lo = max(-c.cx * z / c.fx, camera.baseline_m - camera.right_cx * z / c.fx)
    hi = min((c.width - c.cx) * z / c.fx, camera.baseline_m + (c.width - camera.right_cx) * z / c.fx)
    return c.cx + c.fx * (lo + hi) / 2 / z, c.cy


def camera_pose(camera: StereoCameraConfig, view: ViewConfig, rng: np.random.Generator) -> np.ndarray:
    """(4, 4) T_world_camera looking down at the bin (world = bin frame, z up)."""
    down = np.diag([1.0, -1.0, -1.0])  # camera x = world x, camera y = -world y, camera z = -world z
    axis_angle = rng.uniform(0, 2 * np.pi)
    tilt = np.deg2rad(rng.uniform(0, view.tilt_max_deg))
    tilt_vec = tilt * np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0])
    R = Rotation.from_rotvec(tilt_vec).as_matrix() @ down
    u, v = stereo_centre_pixel(camera, view.distance_m)
    p_camera = camera.left.lift(np.array([u, v]), np.asarray(view.distance_m))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ p_camera  # the floor centre (world origin) sits at p_camera in the camera frame
    return T


@dataclass(frozen=True, eq=False)
class SynthScene:
    """A synthetic capture: the scene as a reader would return it, its ground truth and timings;
    ``geometry`` and ``gt_image`` are what it was rendered from (for :class:`sim.labels.SceneLabeller`)."""

    scene: Scene
    gt: GroundTruth
    stereo: StereoImage
    heap: Heap
    timings_s: dict[str, float]
    geometry: SceneGeometry | None = None
    gt_image: GroundTruthImage | None = None


def scene_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def make_scene(
    part: Part,
    bin_config: BinConfig,
    heap_config: HeapConfig,
    camera: StereoCameraConfig,
    view: ViewConfig,
    seed: int,
    index: int = 0,
    scene_file: str = "scene.tif",
) -> SynthScene:
    """Simulate a heap of ``part`` in the bin and capture it with ``camera``."""
    rng = scene_rng(seed, index)
    t0 = time.perf_counter()
    heap = simulate_heap(part, bin_config, heap_config, rng)
    t1 = time.perf_counter()
    T_world_camera = camera_pose(camera, view, rng)
    extra = {
        "heap": {
            **heap_config.to_dict(),
            "dropped": heap.dropped,
            "sim_time_s": heap.sim_time_s,
            "at_rest": heap.at_rest,
        },
        "view": asdict(view),
        "seed": [int(seed), int(index)],
    }
    synth = capture(part, bin_config, heap.T_world_object, camera, T_world_camera, rng, scene_file, extra)
    t2 = time.perf_counter()
    timings = {"heap_s": t1 - t0, "render_s": t2 - t1}
    return SynthScene(synth.scene, synth.gt, synth.stereo, heap, timings, synth.geometry, synth.gt_image)


def capture(
    part: Part,
    bin_config: BinConfig | None,
    T_world_object: np.ndarray,
    camera: StereoCameraConfig,
    T_world_camera: np.ndarray,
    rng: np.random.Generator,
    scene_file: str = "scene.tif",
    extra: dict[str, Any] | None = None,
) -> SynthScene:
    """Render parts at given poses (N, 4, 4) (world frame) in the bin (or with no bin at all)."""
    t0 = time.perf_counter()
    T_camera_world = np.linalg.inv(T_world_camera)
    T_camera_object = T_camera_world @ np.asarray(T_world_object, dtype=np.float64).reshape(-1, 4, 4)
    bin_mesh = bin_config.mesh().apply_transform(T_camera_world) if bin_config is not None else None
    geometry = SceneGeometry.from_poses(part.mesh, T_camera_object, bin_mesh)
    gt_image = render_ground_truth(geometry, camera.left)
    stereo = simulate_stereo(geometry, camera, gt_image, rng)
    source = SceneSource(Path(scene_file), "synthetic", sha256_arrays(stereo.points))
    scene = Scene(
        depth=stereo.depth,
        valid=stereo.valid,
        camera=camera.left,
        source=source,
        T_world_camera=T_world_camera,
        intensity=stereo.intensity,
        points=stereo.points,
    )
    gt = GroundTruth(
        mesh=part.mesh,
        T_camera_object=T_camera_object,
        T_world_camera=np.asarray(T_world_camera, dtype=np.float64),
        bin=bin_config,
        camera=camera,
        part={
            "name": part.name,
            "mesh_sha256": part.mesh_sha256(),
            "wide": part.wide,
            "density_kg_m3": part.density_kg_m3,
            "source": part.source,
            "units": "m",
        },
        scene_file=scene_file,
        extra={**(extra or {}), "artefacts": stereo.reasons, "valid_fraction": float(stereo.valid.mean())},
    )
    heap = Heap(T_world_object=np.asarray(T_world_object), dropped=len(T_world_object), sim_time_s=0.0, at_rest=True)
    return SynthScene(scene, gt, stereo, heap, {"render_s": time.perf_counter() - t0}, geometry, gt_image)


def write_synth_scene(
    path: Path, synth: SynthScene, compress: bool = True, telecentric_pixel_m: float | None = None
) -> dict[str, Any]:
    """Write the scene as an Ensenso point-map TIFF (+ ``_calib.json``, ``_left.png``) with engineer A's
    writer, and its ground truth beside it. With ``telecentric_pixel_m`` also an Ensenso-style
    telecentric top view of the same point cloud (``<stem>_top.tif`` + ``<stem>_top.json``).
    Returns the written paths."""
    from store.write import write_point_map_tiff, write_telecentric_tiff

    path.parent.mkdir(parents=True, exist_ok=True)
    written = [Path(p) for p in write_point_map_tiff(path, synth.scene, compress=compress)]
    gt = dataclasses.replace(synth.gt, scene_file=path.name)
    if telecentric_pixel_m is not None and gt.bin is not None:
        top_path = path.with_name(f"{path.stem}_top.tif")
        top = telecentric_scene(synth, telecentric_pixel_m, top_path)
        written += [Path(p) for p in write_telecentric_tiff(top_path, top, compress=compress)]
        gt = dataclasses.replace(
            gt, extra={**gt.extra, "telecentric": {"scene": top_path.name, "camera": top.camera.to_dict(),
                                                    "T_world_camera": top.T_world_camera.tolist()}}
        )  # fmt: skip
    gt_path = write_ground_truth(gt_path_for(path), gt)
    return {"scene": str(path), "ground_truth": str(gt_path), "files": [str(p) for p in written]}


def telecentric_scene(synth: SynthScene, pixel_size_m: float, path: Path) -> Scene:
    """The telecentric top view (Ensenso ``RenderPointMap``) of a synthetic capture's point cloud,
    over the bin and 20 mm around it."""
    b = synth.gt.bin
    if b is None:
        raise ConfigError("telecentric view: the scene has no bin to frame")
    if not pixel_size_m > 0:
        raise ConfigError(f"--telecentric-pixel-m must be positive, got {pixel_size_m!r}")
    size = (b.inner_length_m + 2 * b.wall_thickness_m + 0.04, b.inner_width_m + 2 * b.wall_thickness_m + 0.04)
    depth, valid, camera, T_world_view = telecentric_top_view(
        synth.scene.point_map(), synth.scene.valid, synth.gt.T_world_camera, (0.0, 0.0), size, pixel_size_m,
        b.wall_height_m + 0.3,
    )  # fmt: skip
    source = SceneSource(path, "synthetic", sha256_arrays(depth))
    return Scene(depth=depth, valid=valid, camera=camera, source=source, T_world_camera=T_world_view)


@dataclass(frozen=True)
class SynthJob:
    """One scene to make in a worker process (everything picklable)."""

    part: str
    units: str
    bin_config: BinConfig
    heap: HeapConfig
    camera: StereoCameraConfig
    view: ViewConfig
    seed: int
    index: int
    path: Path
    telecentric_pixel_m: float | None = None


@functools.cache
def _part(name_or_path: str, units: str) -> Part:
    from sim.parts import get_part

    return get_part(name_or_path, units)


def part_seed(seed: int, part_name: str) -> int:
    """Base seed of one part's scenes in a run (different parts draw different heaps)."""
    return int(np.random.SeedSequence([int(seed), hash_str64(part_name)]).generate_state(1)[0])


def run_job(job: SynthJob) -> dict[str, Any]:
    """Make and write one scene; returns its statistics (for the progress bar and the summary)."""
    t0 = time.perf_counter()
    part = _part(job.part, job.units)
    synth = make_scene(
        part, job.bin_config, job.heap, job.camera, job.view, job.seed, job.index, scene_file=job.path.name
    )
    t1 = time.perf_counter()
    write_synth_scene(job.path, synth, telecentric_pixel_m=job.telecentric_pixel_m)
    return {
        "path": str(job.path),
        "part": part.name,
        "parts_in_bin": synth.gt.count,
        "dropped": synth.heap.dropped,
        "at_rest": synth.heap.at_rest,
        "valid_fraction": round(float(synth.scene.valid.mean()), 4),
        "seconds": {**{k: round(v, 3) for k, v in synth.timings_s.items()}, "write_s": round(time.perf_counter() - t1, 3),
                    "total_s": round(time.perf_counter() - t0, 3)},
    }  # fmt: skip


def run_jobs(jobs: list[SynthJob], workers: int, progress: bool = True) -> list[dict[str, Any]]:
    """Run ``jobs`` in ``workers`` spawned processes (1: here), with a progress bar; results in job order."""
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc="synth", unit="scene", disable=not progress)
    results: list[dict[str, Any]] = []
    for result in map_in_processes(run_job, jobs, workers):
        results.append(result)
        bar.update(1)
    bar.close()
    return results
