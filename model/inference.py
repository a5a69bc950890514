"""Inference with a trained grasp CNN: score candidates in batches, approach for the best few.

Entry points (what the app and the commands use)::

    model = load_model()                          # models/default/, or load_model(path)
    scores, crops = score_candidates(model, scene, candidates)          # (N,) probabilities
    approach = approach_for(model, scene, candidates, indices, gripper)  # poses of a few candidates
    ranked = predict_scene(scene, model, gripper, sampler_config, top_k=10)

Ranking needs only the quality head, so :func:`predict_scene` scores every candidate with the
extractor and quality head and runs the pose decoder on the top K alone (METHOD.md, step 7).
The CPU is the default device; a CUDA GPU is used when available (or ``device=``). Scoring uses a
copy of the network with batch norms folded into the convolutions and channels-last memory
(measured faster on the CPU; outputs equal up to float rounding).
"""

from __future__ import annotations

import os

# Before torch starts its OpenMP pool: threads that sleep instead of spinning when they wait. On a
# small shared CPU the spinning default made convolutions 2-4x slower under load (measured).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from model.approach import (
    CROP_ORTHOGRAPHIC,
    ApproachConfig,
    approach_from_crop_dot,
    clamp_tilt,
    decode_dots,
    four_dof_approach,
    gripper_poses,
    heatmap_probabilities,
    lift_orthographic_dot,
)
from model.checkpoint import Checkpoint, load_checkpoint
from model.collision import CollisionCheckConfig, blocked_only_on_first, free_first, observed_hits
from model.crops import CropConfig, Crops, apply_affines, extract_crops
from model.device import pick_device
from model.gripper import Gripper
from model.guards import GuardConfig, GuardReport, guarded_sample
from model.net import GraspNet, fuse_for_inference
from models import default_checkpoint
from store.candidates import Candidates, id_to_hex
from store.errors import ConfigError
from store.scene import Scene

#: the committed default model (a checkpoint folder, installed with the package: ``models/default/``)
DEFAULT_MODEL = default_checkpoint()


@dataclass
class GraspModel:
    """A checkpoint ready for inference on ``device``.

    checkpoint: what was loaded (network, configs, metrics); crop: the crop configuration the
    network was trained with (crops must be cut with it); batch_size: crops per forward pass;
    approach: what the decoder's dot means (the checkpoint's, version 1 "perspective" for
    checkpoints from before the field).
    """

    checkpoint: Checkpoint
    crop: CropConfig
    device: torch.device
    batch_size: int = 64
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    _scorer: GraspNet | None = field(default=None, repr=False)

    @property
    def net(self) -> GraspNet:
        return self.checkpoint.net

    @property
    def gripper(self) -> Gripper | None:
        """The gripper the model was trained for, when the checkpoint names a complete one."""
        try:
            return Gripper.from_dict(self.checkpoint.gripper, origin="checkpoint gripper")
        except ConfigError:
            return None

    @property
    def scorer(self) -> GraspNet:
        if self._scorer is None:
            fused = fuse_for_inference(self.net).to(self.device)
            if self.device.type == "cpu":
                fused = fused.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            self._scorer = fused
            return fused
        return self._scorer

    def _batches(self, images: np.ndarray):
        s, c = self.crop.size_px, self.crop.channels
        x = np.asarray(images, dtype=np.float32)
        if x.ndim != 4 or x.shape[1:] != (c, s, s):
            raise ValueError(f"images: expected (N, {c}, {s}, {s}), got {x.shape}")
        for start in range(0, len(x), self.batch_size):
            batch = torch.from_numpy(np.ascontiguousarray(x[start : start + self.batch_size])).to(self.device)
            if self.device.type == "cpu":
                batch = batch.contiguous(memory_format=torch.channels_last)
            yield batch

    @torch.inference_mode()
    def score_crops(self, images: np.ndarray) -> np.ndarray:
        """(N, C, S, S) crops -> (N,) float32 feasibility probabilities (quality head only)."""
        out = [torch.sigmoid(self.scorer.quality(b)).float().cpu().numpy() for b in self._batches(images)]
        return np.concatenate(out) if out else np.zeros(0, np.float32)

    @torch.inference_mode()
    def heatmaps(self, images: np.ndarray) -> np.ndarray:
        """(N, C, S, S) crops -> (N, S, S) float32 approach-dot probabilities (pose decoder), as the
        model's decode reads them (:func:`model.approach.heatmap_probabilities`)."""
        out = [self.scorer.heatmap(b).float().cpu().numpy() for b in self._batches(images)]
        s = self.crop.size_px
        logits = np.concatenate(out) if out else np.zeros((0, s, s), np.float32)
        return heatmap_probabilities(logits, self.approach.decode)


def load_model(
    path: Path | str | None = None, device: str | torch.device | None = None, batch_size: int = 64
) -> GraspModel:
    """A checkpoint folder (default: :data:`DEFAULT_MODEL`) as a :class:`GraspModel`.

    Raises :class:`ConfigError` naming the folder when it is not a usable checkpoint, or when its
    crop configuration does not fit its network.
    """
    folder = Path(path) if path is not None else DEFAULT_MODEL
    checkpoint = load_checkpoint(folder)
    crop = checkpoint_crop(checkpoint)
    dev = pick_device(device)
    checkpoint.net.to(dev)
    try:
        approach = ApproachConfig.from_dict(checkpoint.approach)
    except ConfigError as error:
        raise ConfigError(f"{folder}: {error}") from None
    return GraspModel(checkpoint=checkpoint, crop=crop, device=dev, batch_size=batch_size, approach=approach)


def checkpoint_crop(checkpoint: Checkpoint) -> CropConfig:
    """The checkpoint's crop configuration; :class:`ConfigError` when its size does not fit the network."""
    crop = CropConfig.from_dict(checkpoint.crop)
    if crop.size_px != checkpoint.net_config.crop_size:
        raise ConfigError(
            f"{checkpoint.path}: crop.size_px {crop.size_px} differs from the network's crop_size "
            f"{checkpoint.net_config.crop_size}"
        )
    return crop


def score_candidates(model: GraspModel, scene: Scene, candidates: Candidates) -> tuple[np.ndarray, Crops]:
    """Crops of every candidate and their (N,) float32 feasibility probabilities."""
    crops = extract_crops(scene, candidates, model.crop)
    return model.score_crops(crops.images), crops


@dataclass(frozen=True, eq=False)
class Approach:
    """The predicted approach of K candidates (camera frame, metres).

    index: (K,) positions in the candidates; heatmaps: (K, S, S) probabilities;
    dot_crop / dot_uv: (K, 2) the heatmap peak in crop / image pixels;
    vector_m: (K, 3) the approach pose vector v (grasp centre -> tip, length L, pointing back
    towards where the gripper comes from); approach: (K, 3) unit direction the gripper moves in
    (= -v / |v|, the gripper frame's z); T_camera_gripper: (K, 4, 4); tilt_clamped: (K,) bool,
    approaches the tilt guard turned back (None: no guard); vertical: (K,) bool, approaches
    replaced by straight down (:meth:`straight_down`; heatmaps and dots stay the decoder's; None:
    none was).
    """

    index: np.ndarray
    heatmaps: np.ndarray
    dot_crop: np.ndarray
    dot_uv: np.ndarray
    vector_m: np.ndarray
    approach: np.ndarray
    T_camera_gripper: np.ndarray
    tilt_clamped: np.ndarray | None = None
    vertical: np.ndarray | None = None

    def take(self, rows: np.ndarray) -> Approach:
        """The approaches at positions ``rows`` (K',) of these K, in that order (every field is a
        per-approach array or None)."""
        r = np.asarray(rows, dtype=np.int64)
        columns = {f.name: getattr(self, f.name) for f in fields(self)}
        return replace(self, **{name: None if value is None else value[r] for name, value in columns.items()})

    def straight_down(self, rows: np.ndarray, vector_m: np.ndarray, T_camera_gripper: np.ndarray) -> Approach:
        """These approaches with those at ``rows`` (K,) bool replaced by straight down the camera
        axis: ``vector_m`` (K, 3) and ``T_camera_gripper`` (K, 4, 4) the straight-down ones of all K."""
        m = np.asarray(rows, bool)
        v = np.where(m[:, None], vector_m, self.vector_m)
        return replace(
            self,
            vector_m=v,
            approach=np.where(m[:, None], -vector_m / np.linalg.norm(vector_m, axis=1, keepdims=True), self.approach),
            T_camera_gripper=np.where(m[:, None, None], T_camera_gripper, self.T_camera_gripper),
            vertical=m | (False if self.vertical is None else self.vertical),
        )


def approach_for(
    model: GraspModel,
    scene: Scene,
    candidates: Candidates,
    indices: np.ndarray | list[int],
    gripper: Gripper,
    crops: Crops | None = None,
    max_tilt_rad: float | None = None,
) -> Approach:
    """Run the pose decoder on the candidates at ``indices`` and lift their dots to 6-DoF poses.

    crops: the crops of *all* candidates when already cut (from :func:`score_candidates`);
    max_tilt_rad: approaches tilted more than this from the view axis are turned back to it
    (:func:`model.guards.clamp_tilt`; ``Approach.tilt_clamped`` says which).
    """
    index = np.asarray(indices, dtype=np.int64).reshape(-1)
    if len(index) and (index.min() < 0 or index.max() >= len(candidates)):
        raise ValueError(f"indices: must lie in [0, {len(candidates)}), got {index.min()}..{index.max()}")
    chosen = candidates.subset(index)
    if crops is None:
        crops = extract_crops(scene, chosen, model.crop)
        images, c2i = crops.images, crops.crop_to_image
    else:
        images, c2i = crops.images[index], crops.crop_to_image[index]
    maps = model.heatmaps(images)
    dot_crop = decode_dots(maps, model.approach.decode)
    center = chosen.center_m.astype(np.float64)
    closing = chosen.closing_m
    v = lift_crop_dots(model, scene, chosen, dot_crop, c2i, gripper)
    clamped = np.zeros(len(index), bool)
    if max_tilt_rad is not None:
        v, clamped = clamp_tilt(v, closing, max_tilt_rad)
    dot_uv = apply_affines(c2i, dot_crop) if len(index) else np.zeros((0, 2))
    T = gripper_poses(center, closing, v)
    return Approach(
        index=index,
        heatmaps=maps,
        dot_crop=dot_crop,
        dot_uv=dot_uv,
        vector_m=v,
        approach=T[:, :3, 2].copy(),
        T_camera_gripper=T,
        tilt_clamped=clamped,
    )


def lift_crop_dots(
    model: GraspModel,
    scene: Scene,
    chosen: Candidates,
    dot_crop: np.ndarray,
    crop_to_image: np.ndarray,
    gripper: Gripper,
) -> np.ndarray:
    """(K, 2) crop pixels of approach dots of the K ``chosen`` candidates -> (K, 3) approach vectors v
    (camera frame, length L), in the model's representation (:mod:`model.approach`)."""
    center = chosen.center_m.astype(np.float64)
    if model.approach.representation == CROP_ORTHOGRAPHIC:
        return lift_orthographic_dot(
            dot_crop, chosen.angle_rad, chosen.closing_m, model.approach, model.crop.size_px, gripper.approach_length_m
        )
    # version 1: as the checkpoint was trained
    return approach_from_crop_dot(
        dot_crop, crop_to_image, center, chosen.closing_m, scene.camera, gripper.approach_length_m
    )


@dataclass(frozen=True, eq=False)
class RankedGrasps:
    """The best K grasps of a scene, best first, and the scores of all its candidates.

    candidates: every sampled candidate; scores: (N,) their probabilities; approach: the K best
    (``approach.index`` ranks them); seconds: wall time per step (sample, crop+score, approach).
    """

    scene_id: str
    candidates: Candidates
    scores: np.ndarray
    approach: Approach
    seconds: dict[str, float]
    guards: GuardReport | None = None
    observed_hits: np.ndarray | None = None
    """(K,) with the collision check: observed points in each grasp's swept gripper (:mod:`model.collision`)."""

    def __len__(self) -> int:
        return len(self.approach.index)

    @property
    def index(self) -> np.ndarray:
        return self.approach.index

    def to_json(self) -> list[dict[str, Any]]:
        """One JSON-able dict per grasp: rank, candidate id (16 hex), score, T_camera_gripper, approach, ..."""
        a, c = self.approach, self.candidates
        rows = []
        for rank, k in enumerate(a.index.tolist()):
            rows.append(
                {
                    "rank": rank + 1,
                    "candidate": id_to_hex(int(c.ids[k])),
                    "score": round(float(self.scores[k]), 6),
                    "T_camera_gripper": np.round(a.T_camera_gripper[rank], 6).tolist(),
                    "approach": np.round(a.approach[rank], 6).tolist(),
                    "closing": np.round(c.closing_m[k], 6).tolist(),
                    "width_m": round(float(c.width_m[k]), 6),
                    "center_m": np.round(c.center_m[k].astype(np.float64), 6).tolist(),
                    "center_uv": np.round(c.center_uv[k].astype(np.float64), 2).tolist(),
                    "dot_uv": np.round(a.dot_uv[rank], 2).tolist(),
                    "angle_rad": round(float(c.angle_rad[k]), 6),
                }
                | ({} if self.observed_hits is None else {"observed_hits": int(self.observed_hits[rank])})
                | ({} if a.vertical is None else {"vertical_fallback": bool(a.vertical[rank])})
            )
        return rows


#: with a collision check, how many of the best-scored candidates :func:`predict_scene` looks at
CHECK_POOL = 40


def rank(scores: np.ndarray, top_k: int) -> np.ndarray:
    """Indices of the ``top_k`` highest scores, best first (ties: lower index first)."""
    if top_k < 0:
        raise ValueError(f"top_k must be >= 0, got {top_k}")
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    return order[:top_k]


def predict_scene(
    scene: Scene,
    model: GraspModel,
    gripper: Gripper,
    sampler_config: Any = None,
    top_k: int = 10,
    candidates: Candidates | None = None,
    roi: Any = None,
    guards: GuardConfig | None = None,
    collision_check: CollisionCheckConfig | None = None,
    vertical_fallback: bool = False,
) -> RankedGrasps:
    """Scene -> ranked 6-DoF grasps: sample (unless ``candidates`` are given), crop, score all,
    decode the approach of the ``top_k`` best, lift to ``T_camera_gripper``.

    collision_check: of the :data:`CHECK_POOL` best (at least ``top_k``), the grasps whose gripper
    on its predicted approach hits nothing seen in the depth come first (:mod:`model.collision`;
    ``RankedGrasps.observed_hits``), None: rank by score alone. vertical_fallback (with the check):
    a grasp whose predicted approach hits something seen and whose approach straight down does
    not comes straight down (``Approach.vertical``).

    sampler_config: a :class:`model.sampling.SamplerConfig` (None: its defaults); roi: an
    optional :class:`model.sampling.RegionOfInterest` (e.g. the inside of the bin); guards: the
    real-depth guards (:mod:`model.guards`: sampling in the working volume, narrow and tilted
    candidates dropped, approach tilt limited; ``RankedGrasps.guards`` reports them), None: none.
    """
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    report: GuardReport | None = None
    if candidates is None:
        from model.sampling import SamplerConfig, sample_candidates

        config = sampler_config or SamplerConfig()
        if guards is not None:
            candidates, _, report = guarded_sample(scene, gripper, config, guards, roi=roi)
        else:
            candidates = sample_candidates(scene, gripper, config, roi=roi)
    t1 = time.perf_counter()
    seconds["sample"] = t1 - t0
    scores, crops = score_candidates(model, scene, candidates)
    t2 = time.perf_counter()
    seconds["score"] = t2 - t1
    max_tilt = np.radians(guards.max_tilt_deg) if guards is not None and guards.enabled else None
    hits = None
    if collision_check is None:
        approach = approach_for(model, scene, candidates, rank(scores, top_k), gripper, crops=crops,
                                max_tilt_rad=max_tilt)  # fmt: skip
    else:
        pool = approach_for(model, scene, candidates, rank(scores, max(top_k, CHECK_POOL)), gripper, crops=crops,
                            max_tilt_rad=max_tilt)  # fmt: skip
        point_map, widths = scene.point_map(), candidates.width_m[pool.index]
        pool_hits = observed_hits(point_map, scene.camera, pool.T_camera_gripper, widths, gripper, collision_check)
        if vertical_fallback:
            down = four_dof_approach(len(pool.index), gripper.approach_length_m)
            T_down = gripper_poses(candidates.center_m[pool.index].astype(np.float64),
                                   candidates.closing_m[pool.index], down)  # fmt: skip
            hits_down = observed_hits(point_map, scene.camera, T_down, widths, gripper, collision_check)
            blocked = blocked_only_on_first(pool_hits, hits_down, collision_check)
            pool = pool.straight_down(blocked, down, T_down)
            pool_hits = np.where(blocked, hits_down, pool_hits)
        rows = free_first(np.arange(len(pool.index)), pool_hits, collision_check)[:top_k]
        approach, hits = pool.take(rows), pool_hits[rows]
    seconds["approach"] = time.perf_counter() - t2
    if report is not None and approach.tilt_clamped is not None:
        report.tilt_clamped = int(approach.tilt_clamped.sum())
    return RankedGrasps(
        scene_id=scene.scene_id,
        candidates=candidates,
        scores=scores,
        approach=approach,
        seconds=seconds,
        guards=report,
        observed_hits=hits,
    )
