"""Labelled crops for both training stages from synthetic scenes (``binpick dataset``).

Per scene: read it with the same reader as a real export (:func:`store.read.read_scene`), sample
candidates with the grasp sampler inside the bin (the inner rim projected into the image is the
region of interest), label them from the ground truth (:mod:`sim.labels`), cut crops
(:func:`model.crops.extract_crops`) and project the approach labels into them.

The dataset folder (read by :mod:`model.data`; the shards written and read by :mod:`model.shards`)::

    meta.json              {"crop": CropConfig dict, "gripper": Gripper dict, "parts": [names],
                            "seed": sampler seed, "sampler": ..., "labels": LabelConfig dict,
                            "gt_candidates", "gt_in_stage1" (GroundTruthCandidates),
                            "scenes": [...], "counts": {...}}
    stage1/shard-00000.npz crops float16 (N, C, S, S) (C = crop.channels: 1 height, 2 height + validity), label uint8 (N,) (1 = feasible),
                           scene <U64 (N,), part <U32 (N,); also reason uint8 (N,) (index into
                           sim.labels.REASONS), feasible_4dof uint8 (N,) (straight down
                           succeeds), reason_4dof uint8 (N,), candidate_id int64 (N,)
    stage2/shard-00000.npz crops float16 (N, C, S, S) (C = crop.channels: 1 height, 2 height + validity), target_uv float32 (N, 2) crop pixel (col, row), sub-pixel
                           of the approach label, scene, part; also approach_v float32 (N, 3)
                           (camera frame, metres), tilt_deg float32 (N,), candidate_id int64 (N,)

With ``--previews N``, ``previews/<scene>.png`` shows the first N scenes' candidates coloured by
label (:mod:`sim.preview`).

Stage 2 holds the feasible candidates whose approach dot falls inside the crop: the sampler's, and
those from grasps sampled on the part's mesh (:mod:`sim.gt_grasps`; ``source`` says which).
Both stages carry ``source`` <U12 (N,): ``sampler`` or ``ground-truth``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from model.approach import CROP_ORTHOGRAPHIC, ApproachConfig, approach_dot_in_crop, orthographic_dot
from model.crops import CropConfig, extract_crops
from model.gripper import Gripper
from model.sampling import RegionOfInterest, SamplerConfig, sample_candidates
from model.shards import SHARD_GLOB, ShardWriter, shard_index
from sim.ground_truth import GT_SUFFIX, GroundTruth, read_ground_truth
from sim.labels import LabelConfig, SceneLabeller
from sim.workers import map_in_processes
from store.candidates import hash_str64
from store.errors import BinpickError
from store.jsonio import read_json
from store.read import read_scene
from store.write import atomic_file, atomic_folder

SHARD_SIZE = 8192


@dataclass(frozen=True)
class GroundTruthCandidates:
    """The candidates a dataset adds to the sampler's per scene: antipodal grasps sampled on the
    part's mesh (:mod:`sim.gt_grasps`, the paper's stage-2 source). Their feasible ones join stage 2,
    and stage 1 too when ``gt_in_stage1``. The field names are ``binpick dataset``'s flags
    (``--gt-candidates``, ``--gt-in-stage1``; the docstrings their help) and meta.json's keys."""

    gt_candidates: int = 300
    """Extra candidates per scene from antipodal grasps sampled on the part's mesh (stage 2; 0 = none)."""
    gt_in_stage1: bool = False
    """Put those extra candidates into stage 1 as well (by default stage 1 holds the sampler's only)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class DatasetConfig:
    """Everything that decides a dataset's content (stored in its meta.json)."""

    crop: CropConfig
    gripper: Gripper
    sampler: SamplerConfig
    labels: LabelConfig
    ground_truth: GroundTruthCandidates = field(default_factory=GroundTruthCandidates)
    approach: ApproachConfig | None = None
    """What the stage-2 dot means (stored in meta.json, then with the model trained on it); None:
    crop-orthographic, scaled to the crop and the gripper's approach length (:meth:`ApproachConfig.for_crop`)."""

    @property
    def approach_config(self) -> ApproachConfig:
        if self.approach is not None:
            return self.approach
        return ApproachConfig.for_crop(self.crop.size_px, self.gripper.approach_length_m)


def bin_roi(gt: GroundTruth) -> RegionOfInterest | None:
    """The bin's inner rim projected into the image: contacts outside it are not sampled."""
    if gt.bin is None:
        return None
    a, b, h = gt.bin.inner_length_m / 2, gt.bin.inner_width_m / 2, gt.bin.wall_height_m
    rim = np.array([[a, b, h], [-a, b, h], [-a, -b, h], [a, -b, h]])
    T = np.linalg.inv(gt.T_world_camera)
    uv = gt.camera.left.project(rim @ T[:3, :3].T + T[:3, 3])
    return RegionOfInterest(polygons_uv=(tuple((float(u), float(v)) for u, v in uv),))


def find_synthetic_scenes(folder: Path) -> list[Path]:
    """Scene files with a ground-truth sidecar under ``folder`` (recursively), sorted."""
    if not folder.is_dir():
        raise BinpickError(f"--scenes: {folder} is not a folder")
    found = []
    for gt_path in sorted(folder.rglob(f"*{GT_SUFFIX}")):  # one per scene file
        data = read_json(gt_path, "ground truth")
        if not isinstance(data, dict):
            raise BinpickError(f"{gt_path}: ground truth is not a JSON object")
        scene_path = gt_path.with_name(str(data.get("scene", "")))
        if scene_path.is_file():
            found.append(scene_path)
    if not found:
        raise BinpickError(f"--scenes: no synthetic scenes (*{GT_SUFFIX} beside a scene file) under {folder}")
    return found


def _crop_arrays(scene, candidates, labels, config: DatasetConfig, name: str, part: str, source: str):
    """Stage-1 and stage-2 arrays of one batch of labelled candidates."""
    crops = extract_crops(scene, candidates, config.crop)
    size = config.crop.size_px
    n = len(candidates)
    stage1 = {
        "crops": crops.images.astype(np.float16),
        "label": labels.feasible.astype(np.uint8),
        "scene": np.full(n, name, dtype="<U64"),
        "part": np.full(n, part, dtype="<U32"),
        "reason": labels.reason.astype(np.uint8),
        "feasible_4dof": labels.feasible_4dof.astype(np.uint8),
        "reason_4dof": labels.reason_4dof.astype(np.uint8),
        "candidate_id": candidates.ids.astype(np.int64),
        "source": np.full(n, source, dtype="<U12"),
    }
    with_v = np.flatnonzero(labels.feasible & np.all(np.isfinite(labels.approach_v), axis=1))
    representation = config.approach_config
    if representation.representation == CROP_ORTHOGRAPHIC:
        dot = orthographic_dot(labels.approach_v[with_v], candidates.angle_rad[with_v], representation, size)
    else:  # version 1: the tip projected through the camera
        dot = approach_dot_in_crop(
            labels.approach_v[with_v],
            candidates.center_m[with_v].astype(np.float64),
            scene.camera,
            crops.image_to_crop[with_v],
        )
    target = dot.reshape(-1, 2)  # sub-pixel: rounding would bias the label by up to half a pixel
    pixel = np.rint(target)  # the positive pixel the trainer marks must lie in the crop
    inside = np.all((pixel >= 0) & (pixel < size), axis=1)
    keep = with_v[inside]
    stage2 = {
        "crops": stage1["crops"][keep],
        "target_uv": target[inside].astype(np.float32),
        "scene": stage1["scene"][keep],
        "part": stage1["part"][keep],
        "approach_v": labels.approach_v[keep].astype(np.float32),
        "tilt_deg": labels.tilt_deg[keep].astype(np.float32),
        "candidate_id": stage1["candidate_id"][keep],
        "source": stage1["source"][keep],
    }
    return stage1, stage2, int((~inside).sum())


def _concat(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([a[k], b[k]]) for k in a}


def label_scene(path: Path, config: DatasetConfig, preview: bool = False) -> dict[str, Any]:
    """Crops and labels of one synthetic scene: arrays for stage 1 and stage 2, and statistics
    (and with ``preview`` a PNG of the sampler's candidates coloured by label, :mod:`sim.preview`)."""
    from sim.gt_grasps import scene_candidates

    t0 = time.perf_counter()
    scene = read_scene(path)
    gt = read_ground_truth(path)
    candidates = sample_candidates(scene, config.gripper, config.sampler, bin_roi(gt))
    t1 = time.perf_counter()
    labeller = SceneLabeller(gt, config.gripper, config.labels)
    labels = labeller.label(candidates)
    rng = np.random.default_rng(np.random.SeedSequence([config.sampler.seed, hash_str64(scene.scene_id)]))
    extra = scene_candidates(scene, gt, labeller.image, config.gripper, config.ground_truth.gt_candidates, rng)
    extra_labels = labeller.label(extra)
    t2 = time.perf_counter()
    name = f"{path.stem}@{scene.scene_id[:8]}"
    part = str(gt.part["name"])
    s1, s2, outside = _crop_arrays(scene, candidates, labels, config, name, part, "sampler")
    e1, e2, e_outside = _crop_arrays(scene, extra, extra_labels, config, name, part, "ground-truth")
    stage1 = _concat(s1, e1) if config.ground_truth.gt_in_stage1 else s1
    stage2 = _concat(s2, e2)
    t3 = time.perf_counter()
    stats = {
        "scene": name,
        "path": str(path),
        "part": part,
        "candidates": len(candidates),
        "feasible": int(labels.feasible.sum()),
        "gt_candidates": len(extra),
        "gt_feasible": int(extra_labels.feasible.sum()),
        "stage1": len(stage1["crops"]),
        "stage2": len(stage2["crops"]),
        "dot_outside_crop": outside + e_outside,
        "feasible_4dof": int(labels.feasible_4dof.sum()),
        "feasible_6dof": int(labels.feasible_6dof.sum()),
        "reasons": labels.reason_counts(),
        "seconds": {"sample": t1 - t0, "label": t2 - t1, "crop": t3 - t2},
    }
    result: dict[str, Any] = {"stage1": stage1, "stage2": stage2, "stats": stats}
    if preview:
        import cv2

        from sim.preview import label_preview

        result["preview_png"] = cv2.imencode(".png", label_preview(scene, candidates, labels))[1].tobytes()
    return result


def _label_scene_job(job: tuple[Path, DatasetConfig, bool]) -> dict[str, Any]:
    return label_scene(*job)


def iter_labelled(
    paths: list[Path], config: DatasetConfig, workers: int, previews: int = 0
) -> Iterator[dict[str, Any]]:
    """Labelled scenes in input order, made by ``workers`` processes (1: in this process); the
    first ``previews`` scenes come with a label preview."""
    jobs = [(p, config, k < previews) for k, p in enumerate(paths)]
    return map_in_processes(_label_scene_job, jobs, workers)


PROGRESS = "progress.json"
CHECKPOINT_SCENES = 32
"""With ``resume``, the partial folder's state is saved after every this many scenes."""


def partial_folder(out: Path) -> Path:
    """Where a resumable build works until it is complete (a hidden sibling of ``out``)."""
    return out.with_name(f".{out.name}.partial")


def build_dataset(
    paths: list[Path],
    out: Path,
    config: DatasetConfig,
    workers: int = 1,
    progress: bool = True,
    previews: int = 0,
    resume: bool = False,
) -> dict[str, Any]:
    """Write the dataset folder ``out`` from synthetic scene files; returns meta.json's content.

    The folder appears only when complete. Without ``resume`` nothing is left behind on an error;
    with it, the work goes on in :func:`partial_folder` (``progress.json`` there says which scenes
    are written, saved every :data:`CHECKPOINT_SCENES` scenes), and a build stopped for any reason
    and started again with the same scenes and configuration goes on from there.
    """
    if out.exists() and any(out.iterdir()):
        raise BinpickError(f"--out: {out} exists and is not empty; choose a new folder")
    if not resume:
        with atomic_folder(out) as work:  # a hidden sibling, renamed into place when complete
            return _build(paths, work, config, workers, progress, previews, None)
    work = partial_folder(out)
    work.mkdir(parents=True, exist_ok=True)
    meta = _build(paths, work, config, workers, progress, previews, work / PROGRESS)
    (work / PROGRESS).unlink(missing_ok=True)
    if out.exists():
        out.rmdir()  # empty, checked above
    work.rename(out)
    return meta


def _config_record(config: DatasetConfig) -> dict[str, Any]:
    return json.loads(json.dumps({"crop": config.crop.to_dict(), "gripper": config.gripper.to_dict(),
                                  "approach": config.approach_config.to_dict(), "sampler": config.sampler.to_dict(),
                                  "labels": config.labels.to_dict(), **config.ground_truth.to_dict()}))  # fmt: skip


def _restore(state_path: Path, paths: list[Path], config: DatasetConfig, writers: dict[int, ShardWriter]) -> dict:
    """The saved progress of a resumable build (empty at the start); shards written after the last
    save are removed, the writers continue the numbering."""
    saved: dict[str, Any] = {"config": _config_record(config), "scenes": [], "parts": [], "seconds": 0.0}
    if state_path.is_file():
        saved = read_json(state_path, "dataset progress")
        if saved.get("config") != _config_record(config):
            raise BinpickError(
                f"{state_path}: the partial dataset was made with another configuration; "
                f"remove {state_path.parent} or give the same options"
            )
        done = [scene["path"] for scene in saved["scenes"]]
        if [str(p) for p in paths[: len(done)]] != done:
            raise BinpickError(
                f"{state_path}: the partial dataset was made from other scenes; remove {state_path.parent}"
            )
    for stage, writer in writers.items():
        record = saved.get("writers", {}).get(str(stage), {"written": 0, "total": 0, "positives": 0})
        writer.written, writer.total, writer.positives = record["written"], record["total"], record["positives"]
        for shard in writer.folder.glob(SHARD_GLOB):
            if shard_index(shard) >= writer.written:
                shard.unlink()
    return saved


def _save_progress(state_path: Path, saved: dict[str, Any], writers: dict[int, ShardWriter]) -> None:
    for writer in writers.values():
        writer.close()  # everything so far is in whole shards
    saved["writers"] = {str(k): {"written": w.written, "total": w.total, "positives": w.positives}
                        for k, w in writers.items()}  # fmt: skip
    with atomic_file(state_path) as tmp:
        tmp.write_text(json.dumps(saved))


def _build(
    paths: list[Path],
    out: Path,
    config: DatasetConfig,
    workers: int,
    progress: bool,
    previews: int,
    state_path: Path | None,
) -> dict[str, Any]:
    from tqdm import tqdm

    t0 = time.perf_counter()
    writers = {1: ShardWriter(out / "stage1", SHARD_SIZE), 2: ShardWriter(out / "stage2", SHARD_SIZE)}
    saved: dict[str, Any] = {"scenes": [], "parts": [], "seconds": 0.0}
    if state_path is not None:
        saved = _restore(state_path, paths, config, writers)
    scenes, parts = saved["scenes"], saved["parts"]
    todo = paths[len(scenes) :]
    bar = tqdm(total=len(paths), initial=len(scenes), desc="dataset", unit="scene", disable=not progress)
    for result in iter_labelled(todo, config, workers, max(0, previews - len(scenes))):
        if "preview_png" in result:
            (out / "previews").mkdir(exist_ok=True)
            (out / "previews" / f"{Path(result['stats']['path']).stem}.png").write_bytes(result["preview_png"])
        writers[1].add(result["stage1"])
        writers[2].add(result["stage2"])
        scenes.append(result["stats"])
        if result["stats"]["part"] not in parts:
            parts.append(result["stats"]["part"])
        bar.update(1)
        bar.set_postfix(crops=writers[1].total, stage2=writers[2].total)
        if state_path is not None and len(scenes) % CHECKPOINT_SCENES == 0:
            saved["seconds"] = saved.get("seconds", 0.0) + time.perf_counter() - t0
            t0 = time.perf_counter()
            _save_progress(state_path, saved, writers)
    bar.close()
    for w in writers.values():
        w.close()
    seconds = time.perf_counter() - t0 + saved.get("seconds", 0.0)
    stage1, stage2 = writers[1].total, writers[2].total
    positives = writers[1].positives
    meta = {
        "crop": config.crop.to_dict(),
        "gripper": config.gripper.to_dict(),
        "approach": config.approach_config.to_dict(),
        "parts": parts,
        "seed": config.sampler.seed,
        "sampler": config.sampler.to_dict(),
        "labels": config.labels.to_dict(),
        **config.ground_truth.to_dict(),  # "gt_candidates", "gt_in_stage1"
        "counts": {
            "scenes": len(scenes),
            "stage1": stage1,
            "stage1_feasible": positives,
            "stage2": stage2,
            "seconds": round(seconds, 2),
            "crops_per_min": round(60 * (stage1 + stage2) / max(seconds, 1e-9), 1),
        },
        "scenes": scenes,
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return meta
