"""``binpick bench`` section ``sample``: candidate sampling and crop extraction on 1280x1024 depth.

The scene is a synthetic bin (made here, deterministic): an Ensenso-N35-like pinhole camera
(fx = fy = 1474 px) 0.65 m above a floor, 40 parts (boxes and bars 15-45 mm across, 15-40 mm
high, at random angles, some on top of others), dropouts and shadows (about 20 % holes).
Keys (medians, milliseconds, wall clock): ``edges_normals_ms``, ``pairing_ms`` (marching, width
and friction tests), ``suppression_ms``, ``sample_ms`` (the whole ``sample_candidates``, at most
2,000 candidates), ``crops_1000_ms`` (1,000 crops with the default resampler), and one
``crops_1000_<method>_ms`` per resampler; ``sample_cpu_ms`` is the process CPU time (less
sensitive to other load on a shared machine; ``sample_load_avg_1min`` says how loaded it was). With the shared Ensenso capture present,
``sample_real_ms`` times the real scene too.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench.load import find_real_ensenso_zip
from bench.timing import median_ms
from model.crops import CropConfig, extract_crops
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.sampling import SamplerConfig, sample_candidates
from store.camera import PinholeCamera
from store.candidates import Candidates
from store.scene import Scene, SceneSource, sha256_arrays


def bench_scene(seed: int = 0, parts: int = 40) -> Scene:
    """The synthetic 1280x1024 bin described in the module docstring."""
    rng = np.random.default_rng(seed)
    camera = PinholeCamera(1280, 1024, 1474.0, 1474.0, 639.5, 511.5)
    depth = np.full((1024, 1280), 0.65, np.float32)
    for _ in range(parts):  # parts of the scene, not pixels
        z_top = float(depth.min()) if rng.random() < 0.2 else 0.65
        length, width = rng.uniform(0.03, 0.12), rng.uniform(0.015, 0.045)
        height = rng.uniform(0.015, 0.04)
        z = z_top - height
        centre = rng.uniform([120, 120], [1160, 900])
        angle = rng.uniform(0, np.pi)
        half = np.array([length, width]) / 2 * camera.fx / z
        axes = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
        corners = centre + (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half) @ axes
        mask = np.zeros(depth.shape, np.uint8)
        cv2.fillPoly(mask, [np.round(corners * 16).astype(np.int32)], 1, shift=4)
        depth = np.where(mask.astype(bool), np.minimum(depth, z), depth)
    depth += rng.normal(0, 0.0003, depth.shape).astype(np.float32)
    dropouts = cv2.GaussianBlur(rng.random(depth.shape).astype(np.float32), (0, 0), 4) < 0.47
    shadows = cv2.dilate((cv2.Sobel(depth, cv2.CV_32F, 1, 0) > 0.02).astype(np.uint8), np.ones((3, 9), np.uint8))
    valid = ~(dropouts | shadows.astype(bool))
    depth = np.where(valid, depth, 0).astype(np.float32)
    source = SceneSource(Path("bench-bin"), "synthetic", sha256_arrays(depth, valid))
    return Scene(depth=depth, valid=valid, camera=camera, source=source)


def _sampling(scene: Scene, gripper: Gripper, config: SamplerConfig, repeats: int) -> tuple[dict[str, Any], Candidates]:
    """Median stage and total times of ``repeats`` samplings after a warm-up, and the candidates."""
    stages: list[dict[str, float]] = []
    wall, cpu = [], []
    candidates = sample_candidates(scene, gripper, config)
    for _ in range(repeats):
        timings: dict[str, float] = {}
        t0, c0 = time.perf_counter(), time.process_time()
        candidates = sample_candidates(scene, gripper, config, timings=timings)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        stages.append(timings)
    out = {k: round(statistics.median(s[k] for s in stages), 1) for k in stages[0]}
    out["sample_ms"] = round(1000 * statistics.median(wall), 1)
    out["sample_cpu_ms"] = round(1000 * statistics.median(cpu), 1)
    return out, candidates


def run(quick: bool) -> dict[str, Any]:
    repeats = 3 if quick else 15
    gripper = Gripper.load(default_gripper_file())
    config = SamplerConfig(max_candidates=2000)
    scene = bench_scene()
    sampled, candidates = _sampling(scene, gripper, config, repeats)
    results: dict[str, Any] = {
        "sample_load_avg_1min": round(os.getloadavg()[0], 2),
        "sample_scene": "synthetic bin 1280x1024, 40 parts, fx 1474 px, floor 0.65 m",
        "sample_valid_fraction": round(scene.valid_fraction, 3),
        "sample_candidates": len(candidates),
        **sampled,
    }
    rng = np.random.default_rng(1)
    pick = rng.choice(len(candidates), 1000, replace=len(candidates) < 1000)
    grasps = candidates.subset(np.sort(pick))
    from model.net import NetConfig  # torch, only once the sampling timings are taken

    size = NetConfig().crop_size
    crop = CropConfig.for_gripper(gripper.opening_max_m, size_px=size)
    results["crops_size_px"] = size
    for method in ("warp_affine", "remap", "grid_sample"):
        results[f"crops_1000_{method}_ms"] = median_ms(
            lambda m=method: extract_crops(scene, grasps, crop, method=m), repeats, warmup=True
        )
    results["crops_1000_ms"] = results["crops_1000_warp_affine_ms"]
    real_zip = find_real_ensenso_zip()
    if real_zip.exists():
        from store.read import read_scene

        real = read_scene(real_zip)
        real_sampled, real_candidates = _sampling(real, gripper, config, max(3, repeats // 3))
        results["sample_real_ms"] = real_sampled["sample_ms"]
        results["sample_real_candidates"] = len(real_candidates)
    return results
