"""One synthetic scene end to end: heap, camera pose, ground-truth render, stereo artefacts, files.

Seeds: scene ``index`` of a run with base ``seed`` draws everything from
``numpy.random.SeedSequence([seed, index])``, so a scene does not depend on how many workers made
the run or in which order.
"""

from __future__ import annotations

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
from sim.render import SceneGeometry, StereoImage, render_ground_truth, simulate_stereo
from store.errors import ConfigError
from store.scene import Scene, SceneSource, sha256_arrays


@dataclass(frozen=True)
class ViewConfig:
    """Where the camera is: ``distance_m`` from the floor's centre along the view axis, which
    looks straight down, tilted by up to ``tilt_max_deg`` about a random horizontal axis. The floor
    centre is put at the middle of the region both stereo cameras see."""

    distance_m: float = 0.75
    tilt_max_deg: float = 4.0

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
    p_camera = camera.left.lift(np.array([u, v]), view.distance_m)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ p_camera  # the floor centre (world origin) sits at p_camera in the camera frame
    return T


@dataclass(frozen=True, eq=False)
class SynthScene:
    """A synthetic capture: the scene as a reader would return it, its ground truth and timings."""

    scene: Scene
    gt: GroundTruth
    stereo: StereoImage
    heap: Heap
    timings_s: dict[str, float]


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
    T_camera_world = np.linalg.inv(T_world_camera)
    T_camera_object = T_camera_world @ heap.T_world_object
    geometry = SceneGeometry.from_poses(part.mesh, T_camera_object, bin_config.mesh().apply_transform(T_camera_world))
    gt_image = render_ground_truth(geometry, camera.left)
    stereo = simulate_stereo(geometry, camera, gt_image, rng)
    t2 = time.perf_counter()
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
        T_world_camera=T_world_camera,
        bin=bin_config,
        camera=camera,
        part={
            "name": part.name,
            "mesh_sha256": part.mesh_sha256(),
            "wide": part.wide,
            "source": part.source,
            "units": "m",
        },
        scene_file=scene_file,
        extra={
            "heap": {
                **heap_config.to_dict(),
                "dropped": heap.dropped,
                "sim_time_s": heap.sim_time_s,
                "at_rest": heap.at_rest,
            },
            "view": asdict(view),
            "seed": [int(seed), int(index)],
            "artefacts": stereo.reasons,
            "valid_fraction": float(stereo.valid.mean()),
        },
    )
    return SynthScene(scene, gt, stereo, heap, {"heap_s": t1 - t0, "render_s": t2 - t1})


def write_synth_scene(path: Path, synth: SynthScene, compress: bool = True) -> dict[str, Any]:
    """Write the scene as an Ensenso point-map TIFF (+ ``_calib.json``) with engineer A's writer,
    and its ground truth beside it. Returns the written paths."""
    from store.write import write_point_map_tiff

    path.parent.mkdir(parents=True, exist_ok=True)
    written = write_point_map_tiff(path, synth.scene, compress=compress)
    gt_path = write_ground_truth(gt_path_for(path), synth.gt)
    return {"scene": str(path), "ground_truth": str(gt_path), "files": [str(p) for p in written]}
