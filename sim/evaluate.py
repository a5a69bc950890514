"""The paper's picking experiment in simulation: 6-DoF (predicted approach) against 4-DoF
(straight down the camera axis), top-1 grasp per attempt, judged against ground truth.

For each part, ``heaps`` fresh heaps are simulated with seeds that no training dataset uses
(:attr:`EvaluateConfig.seed`), captured with the Ensenso-like camera, and picked ``attempts``
times each:

1. sample candidates on the noisy depth image inside the bin (its rim as the region of interest,
   as the training data was sampled, :func:`sim.dataset.bin_roi`), score them all with the CNN, take the best one and
   its predicted approach (:func:`model.inference.predict_scene` with ``top_k=1``);
2. judge that one grasp twice with :meth:`sim.labels.SceneLabeller.judge`: with the predicted
   approach vector (6-DoF) and with ``v = [0, 0, -L]`` (4-DoF: the same rectangle, the gripper
   coming straight down the view axis). A pick succeeds when both fingers touch the same part,
   the contacts lie on it inside the friction cone, it is not mostly occluded, and the gripper
   sweeps in along its approach without touching anything else;
3. remove the part that grasp targets (picked, or cleared by hand after a failure, so the same
   grasp is not tried forever), re-capture the heap without it, and attempt again.

An attempt where the sampler finds no candidate counts as a failure of both. A third,
diagnostic arm ``six_dof_view_axis`` judges the same predicted dot lifted relative to the camera
axis instead of the viewing ray (:func:`view_axis_lift`). Rates are
successes over attempts. :func:`evaluate` returns ``{"per_part": {NAME: {"six_dof", "four_dof",
"attempts", "wide", ...}}, ...}``.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from model.gripper import Gripper
from store.errors import ConfigError

#: the four procedural parts of sim.parts (two small, two wide)
PARTS = ("tee", "bracket", "flange", "channel")


@dataclass(frozen=True)
class EvaluateConfig:
    """parts: names (or mesh paths) for :func:`sim.parts.get_part`; heaps: heaps per part;
    attempts: picks per heap (the targeted part removed between them); seed: base seed of the
    held-out heaps; count_min / count_max: parts per heap; workers: processes (each scores on
    one CPU thread); max_candidates: the sampler's cap."""

    parts: tuple[str, ...] = PARTS
    heaps: int = 50
    attempts: int = 2
    seed: int = 900_001
    count_min: int = 20
    count_max: int = 25
    workers: int = 1
    max_candidates: int = 1000

    def __post_init__(self) -> None:
        if not self.parts:
            raise ConfigError("evaluate: need at least one part")
        for key in ("heaps", "attempts", "workers", "max_candidates"):
            if getattr(self, key) < 1:
                raise ConfigError(f"evaluate: {key} must be >= 1, got {getattr(self, key)}")
        if not 1 <= self.count_min <= self.count_max:
            raise ConfigError(f"evaluate: need 1 <= count_min <= count_max, got {self.count_min}, {self.count_max}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["parts"] = list(self.parts)
        return d


def _part_seed(config: EvaluateConfig, part_index: int) -> int:
    return config.seed + 7919 * part_index


def evaluate_heap(
    part_name: str, part_index: int, heap_index: int, config: EvaluateConfig, model_path: str | None, gripper: Gripper
) -> list[dict[str, Any]]:
    """All attempts on one held-out heap: a list of per-attempt dicts (see :func:`evaluate`)."""
    import torch

    from model.approach import four_dof_approach
    from model.inference import predict_scene
    from model.sampling import SamplerConfig
    from sim.bin import STANDARD_BIN
    from sim.camera import ENSENSO_N35_150457
    from sim.dataset import bin_roi
    from sim.heap import HeapConfig
    from sim.labels import REASONS, LabelConfig, SceneLabeller
    from sim.parts import get_part
    from sim.synth import ViewConfig, capture, make_scene, scene_rng

    if config.workers > 1:
        torch.set_num_threads(1)
    model = cached_model(model_path)
    part = get_part(part_name)
    heap_config = HeapConfig(count_min=config.count_min, count_max=config.count_max)
    seed = _part_seed(config, part_index)
    synth = make_scene(part, STANDARD_BIN, heap_config, ENSENSO_N35_150457, ViewConfig(), seed=seed, index=heap_index)
    rng = scene_rng(seed + 1, heap_index)
    T_world_object = np.asarray(synth.heap.T_world_object)
    sampler = SamplerConfig(max_candidates=config.max_candidates)
    labels = LabelConfig()
    object_grid = None
    rows = []
    for attempt in range(config.attempts):
        if len(T_world_object) == 0:
            break
        if attempt > 0:
            synth = capture(part, STANDARD_BIN, T_world_object, ENSENSO_N35_150457, synth.gt.T_world_camera, rng)
        labeller = SceneLabeller(synth.gt, gripper, labels, object_grid=object_grid)
        object_grid = labeller.object_grid
        ranked = predict_scene(synth.scene, model, gripper, sampler, top_k=1, roi=bin_roi(synth.gt))
        row: dict[str, Any] = {
            "part": part_name,
            "heap": heap_index,
            "attempt": attempt,
            "candidates": len(ranked.candidates),
        }
        if len(ranked) == 0:
            rows.append(
                {
                    **row,
                    "six_dof": False,
                    "four_dof": False,
                    "reason_six": "no_candidate",
                    "reason_four": "no_candidate",
                }
            )
            break
        best = ranked.candidates.subset(ranked.index)
        v6 = ranked.approach.vector_m
        v4 = four_dof_approach(1, gripper.approach_length_m)
        six = labeller.judge(best, v6)
        four = labeller.judge(best, v4)
        view = labeller.judge(
            best, view_axis_lift(ranked.approach.dot_uv, best, synth.scene.camera, gripper.approach_length_m)
        )
        tilt = float(np.degrees(np.arccos(np.clip(-v6[0, 2] / np.linalg.norm(v6[0]), -1, 1))))
        rows.append(
            {
                **row,
                "score": float(ranked.scores[ranked.index[0]]),
                "tilt_deg": tilt,
                "six_dof": bool(six["success"][0]),
                "four_dof": bool(four["success"][0]),
                "six_dof_view_axis": bool(view["success"][0]),
                "reason_six": REASONS[int(six["reason"][0])],
                "reason_four": REASONS[int(four["reason"][0])],
            }
        )
        target = int(six["instance"][0])
        if target < 0:
            _, ids, _ = labeller.geometry.closest(best.center_m.astype(np.float64))
            target = int(ids[0])
        if target < 0 or target >= len(T_world_object):
            break  # the grasp was on the bin: nothing to remove, the next attempt would repeat it
        T_world_object = np.delete(T_world_object, target, axis=0)
    return rows


def view_axis_lift(dot_uv: np.ndarray, grasps: Any, camera: Any, length_m: float) -> np.ndarray:
    """A diagnostic lift of predicted dots (not METHOD.md's): the dot's offset from the grasp centre,
    taken at the centre's depth, is the tilt away from the camera's z axis (not from the viewing
    ray): v = d - sqrt(L² - |d|²) z, then made perpendicular to the stroke. A dot at the crop
    centre then means "straight down the camera axis" wherever the grasp is in the image.

    dot_uv: (K, 2) image pixels; grasps: the K candidates  ->  (K, 3) approach vectors v.
    """
    from model.approach import remove_stroke_component

    P = grasps.center_m.astype(np.float64)
    Q = camera.lift(np.asarray(dot_uv, dtype=np.float64), P[:, 2])
    d = Q - P
    d[:, 2] = 0.0
    planar = np.minimum(np.linalg.norm(d, axis=1), 0.99 * length_m)
    d *= (planar / np.maximum(np.linalg.norm(d, axis=1), 1e-12))[:, None]
    v = d.copy()
    v[:, 2] = -np.sqrt(length_m**2 - planar**2)
    return remove_stroke_component(v, grasps.closing_m, P, length_m)


_MODELS: dict[str | None, Any] = {}


def cached_model(path: Path | str | None = None) -> Any:
    """The :class:`model.inference.GraspModel` at ``path`` (None: the default) on the CPU, loaded once per process."""
    from model.inference import load_model

    key = None if path is None else str(path)
    if key not in _MODELS:
        _MODELS[key] = load_model(key, device="cpu")
    return _MODELS[key]


def summarise(rows: list[dict[str, Any]], wide: dict[str, bool]) -> dict[str, Any]:
    """Per-part rates from per-attempt rows."""
    per_part: dict[str, Any] = {}
    for name in dict.fromkeys(r["part"] for r in rows):
        mine = [r for r in rows if r["part"] == name]
        n = len(mine)
        six = sum(r["six_dof"] for r in mine)
        four = sum(r["four_dof"] for r in mine)
        view = sum(r.get("six_dof_view_axis", False) for r in mine)
        reasons_six: dict[str, int] = {}
        reasons_four: dict[str, int] = {}
        for r in mine:
            reasons_six[r["reason_six"]] = reasons_six.get(r["reason_six"], 0) + 1
            reasons_four[r["reason_four"]] = reasons_four.get(r["reason_four"], 0) + 1
        tilts = [r["tilt_deg"] for r in mine if "tilt_deg" in r]
        per_part[name] = {
            "six_dof": round(six / n, 4) if n else None,
            "four_dof": round(four / n, 4) if n else None,
            "six_dof_view_axis": round(view / n, 4) if n else None,
            "attempts": n,
            "heaps": len({r["heap"] for r in mine}),
            "wide": bool(wide.get(name, False)),
            "six_dof_successes": six,
            "four_dof_successes": four,
            "outcomes_six_dof": reasons_six,
            "outcomes_four_dof": reasons_four,
            "median_tilt_deg": round(float(np.median(tilts)), 2) if tilts else None,
        }
    return per_part


def evaluate(
    config: EvaluateConfig,
    gripper: Gripper,
    model_path: Path | str | None = None,
    progress: bool = True,
    rows_path: Path | None = None,
) -> dict[str, Any]:
    """Run the experiment; returns ``{"per_part": ..., "config": ..., "model": ..., "seconds": ...}``.

    Heaps run interleaved over the parts (heap 0 of every part, then heap 1, ...); with
    ``rows_path`` every attempt is appended there as one JSON line as soon as its heap is done,
    so an interrupted run still leaves balanced, usable results (:func:`summarise_rows_file`).
    """
    from tqdm import tqdm

    from sim.parts import get_part

    wide = {name: get_part(name).wide for name in config.parts}
    jobs = [(name, i, h) for h in range(config.heaps) for i, name in enumerate(config.parts)]
    path = None if model_path is None else str(model_path)
    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc="evaluate-sim heaps", disable=not progress)
    out = rows_path.open("a") if rows_path is not None else None

    def keep(new_rows: list[dict[str, Any]]) -> None:
        rows.extend(new_rows)
        if out is not None:
            out.write("".join(json.dumps({**r, "wide": wide[r["part"]]}) + "\n" for r in new_rows))
            out.flush()
        bar.update(1)

    try:
        if config.workers == 1:
            for name, i, h in jobs:
                keep(evaluate_heap(name, i, h, config, path, gripper))
        else:
            with ProcessPoolExecutor(max_workers=config.workers) as pool:
                futures = [pool.submit(evaluate_heap, name, i, h, config, path, gripper) for name, i, h in jobs]
                for future in futures:
                    keep(future.result())
    finally:
        bar.close()
        if out is not None:
            out.close()
    return {
        "per_part": summarise(rows, wide),
        "config": config.to_dict(),
        "model": path or "model/default",
        "gripper": gripper.name,
        "seconds": round(time.perf_counter() - started, 1),
    }


def summarise_rows_file(path: Path | str) -> dict[str, Any]:
    """``{"per_part": ...}`` from a rows file written by :func:`evaluate` (complete or not)."""
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    wide = {r["part"]: bool(r.get("wide", False)) for r in rows}
    return {"per_part": summarise(rows, wide), "rows": len(rows), "from": str(path)}
