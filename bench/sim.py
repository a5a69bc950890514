"""``binpick bench`` section ``sim``: one 25-part scene end to end, and the dataset throughput.

For each part (quick: the tee only): drop 25 copies (``heap_s``), render the stereo capture
(``render_s``), write it (``write_s``), then what ``binpick dataset`` does per scene: read it back,
sample candidates, label them from the ground truth and cut crops (``labels_s``).
``scene_25_parts_s`` = heap + render + labels (the target is <= 30 s on the 2-core machine);
``dataset_crops_per_min`` = crops (both stages) per minute of the per-scene dataset work, one process.

``evaluate_s_per_attempt``: what ``binpick evaluate-sim`` spends per pick attempt while emptying a
held-out heap (:class:`sim.evaluate.HeapRun`, the default model, one process, ceilings off):
sampling, scoring, the judgements of every arm, and after each success the re-settle in MuJoCo
and the re-render; the first heap's simulation is not counted (target <= 3 s on the 2-core
machine). ``evaluate_cpu_s_per_attempt`` is the same in process CPU time (the wall time grows
when other processes share the cores); ``evaluate_breakdown_s`` splits the wall time.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _one_part(name: str, workdir: Path) -> dict[str, Any]:
    from model.crops import CropConfig, gripper_crop_extent
    from model.gripper import Gripper
    from model.grippers import default_gripper_file
    from model.sampling import SamplerConfig
    from sim.bin import STANDARD_BIN
    from sim.camera import ENSENSO_N35_150457
    from sim.dataset import DatasetConfig, label_scene
    from sim.heap import HeapConfig, simulate_heap
    from sim.labels import LabelConfig
    from sim.parts import get_part
    from sim.synth import ViewConfig, camera_pose, capture, scene_rng, write_synth_scene

    gripper = Gripper.load(default_gripper_file())
    part = get_part(name)
    rng = scene_rng(1234, 0)
    t0 = time.perf_counter()
    heap = simulate_heap(part, STANDARD_BIN, HeapConfig(count_min=25, count_max=25), rng)
    t1 = time.perf_counter()
    T_world_camera = camera_pose(ENSENSO_N35_150457, ViewConfig(), rng)
    synth = capture(part, STANDARD_BIN, heap.T_world_object, ENSENSO_N35_150457, T_world_camera, rng, f"{name}.tif")
    t2 = time.perf_counter()
    path = workdir / f"{name}.tif"
    write_synth_scene(path, synth)
    t3 = time.perf_counter()
    config = DatasetConfig(
        crop=CropConfig(size_px=64, extent=gripper_crop_extent(gripper.opening_max_m)),
        gripper=gripper,
        sampler=SamplerConfig(),
        labels=LabelConfig(),
    )
    result = label_scene(path, config)
    t4 = time.perf_counter()
    crops = len(result["stage1"]["crops"]) + len(result["stage2"]["crops"])
    stats = result["stats"]
    return {
        "parts_in_bin": int(synth.gt.count),
        "heap_s": round(t1 - t0, 3),
        "render_s": round(t2 - t1, 3),
        "write_s": round(t3 - t2, 3),
        "labels_s": round(t4 - t3, 3),
        "scene_25_parts_s": round((t1 - t0) + (t2 - t1) + (t4 - t3), 3),
        "candidates": stats["candidates"],
        "feasible": stats["feasible"],
        "stage2": stats["stage2"],
        "crops": crops,
        "crops_per_min": round(60 * crops / max(t4 - t3, 1e-9), 1),
        "file_mb": round(sum(p.stat().st_size for p in workdir.glob(f"{name}*")) / 1e6, 2),
    }


def evaluate_attempts(quick: bool, part: str = "tee") -> dict[str, Any]:
    """Seconds per evaluate-sim attempt (module docstring) on one held-out heap of ``part``."""
    from model.gripper import Gripper
    from model.grippers import default_gripper_file
    from sim.evaluate import EvaluateConfig, HeapRun, cached_model

    gripper = Gripper.load(default_gripper_file())
    config = EvaluateConfig(parts=(part,), heaps=1, max_attempts=4 if quick else 12, ceilings=False)
    model = cached_model(None)
    run = HeapRun(part, 0, 0, config, model, gripper)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    rows = run.run()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    heap = rows[-1]
    attempts = max(1, heap["attempts"])
    return {
        "evaluate_s_per_attempt": round(wall / attempts, 3),
        "evaluate_cpu_s_per_attempt": round(cpu / attempts, 3),
        "evaluate_attempts": heap["attempts"],
        "evaluate_resettles": heap["removed"],
        "evaluate_breakdown_s": {k: round(v / attempts, 3) for k, v in heap["timings_s"].items()},
    }


def run(quick: bool) -> dict[str, Any]:
    from sim.parts import PROCEDURAL

    names = ["tee"] if quick else sorted(PROCEDURAL)
    per_part = {}
    with tempfile.TemporaryDirectory(prefix="binpick-bench-sim-") as tmp:
        for name in names:  # one scene per part
            per_part[name] = _one_part(name, Path(tmp))
    worst = max(per_part.values(), key=lambda r: r["scene_25_parts_s"])
    total_crops = sum(r["crops"] for r in per_part.values())
    total_label_s = sum(r["labels_s"] for r in per_part.values())
    return {
        "sim": {
            "scene_25_parts_s": worst["scene_25_parts_s"],
            "heap_s": worst["heap_s"],
            "render_s": worst["render_s"],
            "labels_s": worst["labels_s"],
            "dataset_crops_per_min": round(60 * total_crops / max(total_label_s, 1e-9), 1),
            "scene_25_parts_s_median": float(np.median([r["scene_25_parts_s"] for r in per_part.values()])),
            **evaluate_attempts(quick),
            "per_part": per_part,
        }
    }
