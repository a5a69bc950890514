"""Labelled crops for training, as ``binpick dataset`` (sim/) writes them, and the split by scene.

A dataset folder::

    meta.json                    {"crop": CropConfig dict, "gripper": Gripper dict, "parts": [...], "seed": ...}
    stage1/shard-00000.npz       crops float16 (N, C, S, S) (C = crop.channels: 1 height, 2 height + validity), label uint8 (N,) (1 feasible),
                                 scene <U64 (N,) scene id, part <U32 (N,)
    stage2/shard-00000.npz       crops float16 (N, C, S, S) (C = crop.channels: 1 height, 2 height + validity), target_uv float32 (N, 2) crop pixel (col, row)
                                 of the approach label, sub-pixel (older datasets: int16, read as
                                 float32), scene, part

Shards are concatenated in name order; the shard format (its one writer and reader) is
:mod:`model.shards`. Everything is held in memory (float16: 64x64 crops take 8 KiB each, 100,000
crops 800 MiB).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from model.shards import DatasetError, read_stage
from store.candidates import hash_str64
from store.jsonio import read_json


@dataclass(frozen=True)
class DatasetMeta:
    """The dataset's ``meta.json``: crop configuration and gripper the crops were made with."""

    path: Path
    crop: dict[str, Any]
    gripper: dict[str, Any]
    parts: list[Any]
    seed: Any
    raw: dict[str, Any]
    approach: dict[str, Any] | None = None
    """What the stage-2 targets mean (model.approach.ApproachConfig dict); None: written before the
    field, version 1 ("perspective")."""


@dataclass(frozen=True, eq=False)
class CropSet:
    """Crops of one stage. crops: (N, C, S, S) float16 (C: 1 height, 2 height and validity); label: (N,) uint8 (stage 1) or None;
    target_uv: (N, 2) float32 sub-pixel (stage 2) or None; scene, part: (N,) str."""

    crops: np.ndarray
    scene: np.ndarray
    part: np.ndarray
    label: np.ndarray | None = None
    target_uv: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.crops)

    @property
    def crop_size(self) -> int:
        return int(self.crops.shape[-1])

    @property
    def channels(self) -> int:
        return int(self.crops.shape[1])

    def subset(self, index: np.ndarray) -> CropSet:
        return CropSet(
            crops=self.crops[index],
            scene=self.scene[index],
            part=self.part[index],
            label=None if self.label is None else self.label[index],
            target_uv=None if self.target_uv is None else self.target_uv[index],
        )

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "crops": len(self),
            "scenes": len(np.unique(self.scene)),
            "parts": sorted(set(self.part.tolist())),
        }
        if self.label is not None:
            d["positive_fraction"] = float(self.label.mean()) if len(self) else 0.0
        return d


def read_meta(folder: Path | str) -> DatasetMeta:
    folder = Path(folder)
    path = folder / "meta.json"
    raw = read_json(path, error=DatasetError, missing=f"{folder}: not a dataset folder (no meta.json)")
    if not isinstance(raw, dict) or not isinstance(raw.get("crop"), dict) or not isinstance(raw.get("gripper"), dict):
        raise DatasetError(f"{path}: expected an object with 'crop' and 'gripper' objects")
    return DatasetMeta(
        path=folder,
        crop=raw["crop"],
        gripper=raw["gripper"],
        parts=list(raw.get("parts", [])),
        seed=raw.get("seed"),
        raw=raw,
        approach=raw.get("approach"),
    )


#: the parts of meta.json that must agree for crops of several folders to be trained on together
SAME_IN_EVERY_FOLDER = ("crop", "gripper", "approach", "labels", "sampler")


def read_metas(folders: list[Path] | tuple[Path, ...]) -> DatasetMeta:
    """The meta of one or more dataset folders trained on together (their crops concatenated).

    Every folder must have been made with the same crop, gripper, approach representation,
    labels and sampler (:data:`SAME_IN_EVERY_FOLDER`); the first difference is refused naming
    both folders and the field. The result is the first folder's meta with the parts and seeds of all.
    """
    if not folders:
        raise DatasetError("no dataset folder given")
    metas = [read_meta(f) for f in folders]
    first = metas[0]
    for other in metas[1:]:
        for key in SAME_IN_EVERY_FOLDER:
            if first.raw.get(key) != other.raw.get(key):
                raise DatasetError(
                    f"{other.path}: meta.json {key!r} differs from {first.path}'s; "
                    "only datasets made with the same configuration can be trained on together"
                )
    if len(metas) == 1:
        return first
    parts = sorted({str(p) for m in metas for p in m.parts})
    return DatasetMeta(
        path=first.path,
        crop=first.crop,
        gripper=first.gripper,
        parts=parts,
        seed=[m.seed for m in metas],
        raw=first.raw,
        approach=first.approach,
    )


def load_stages(folders: list[Path] | tuple[Path, ...], stage: int) -> CropSet:
    """:func:`load_stage` of each folder, concatenated (check them first with :func:`read_metas`).

    Scene ids are kept as written; the same scene id in two folders is refused (the split by
    scene would put one scene's crops on both sides)."""
    sets = [load_stage(f, stage) for f in folders]
    if len(sets) == 1:
        return sets[0]
    seen: dict[str, Path] = {}
    for folder, crop_set in zip(folders, sets, strict=True):
        for scene in np.unique(crop_set.scene):
            if str(scene) in seen:
                raise DatasetError(f"{folder}: scene {scene} is also in {seen[str(scene)]}")
            seen[str(scene)] = Path(folder)
    shapes = {c.crops.shape[1:] for c in sets}
    if len(shapes) != 1:
        raise DatasetError(f"datasets {', '.join(map(str, folders))} have different crop shapes {sorted(shapes)}")
    label = np.concatenate([c.label for c in sets if c.label is not None]) if stage == 1 else None
    target = np.concatenate([c.target_uv for c in sets if c.target_uv is not None]) if stage == 2 else None
    return CropSet(
        crops=np.concatenate([c.crops for c in sets]),
        scene=np.concatenate([c.scene for c in sets]),
        part=np.concatenate([c.part for c in sets]),
        label=label,
        target_uv=target,
    )


def load_stage(folder: Path | str, stage: int) -> CropSet:
    """All shards of ``stage`` (1 or 2) of a dataset folder, concatenated (:func:`model.shards.read_stage`)."""
    merged = read_stage(folder, stage)
    return CropSet(
        crops=merged["crops"].astype(np.float16, copy=False),
        scene=merged["scene"].astype(str),
        part=merged["part"].astype(str),
        label=merged["label"].astype(np.uint8) if stage == 1 else None,
        target_uv=merged["target_uv"].astype(np.float32) if stage == 2 else None,
    )


def split_by_scene(scene: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (train, validation) with every scene wholly on one side.

    A scene goes to validation when a seeded hash of its id falls below ``val_fraction``, so the
    split of a scene does not change when other scenes are added, and stage 1 and stage 2 (made
    from the same scenes) hold out the same scenes. At least one scene is held out when there are
    two or more.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise DatasetError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
    names = np.unique(scene)
    if len(names) == 0 or val_fraction == 0.0:
        return np.arange(len(scene)), np.zeros(0, dtype=np.int64)
    key = np.array([hash_str64(f"{seed}:{s}") / float(1 << 63) for s in names])
    held = key < val_fraction
    if not held.any() and len(names) >= 2:
        held[np.argmin(key)] = True
    if held.all():
        held[np.argmax(key)] = False
    is_val = np.isin(scene, names[held])
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def resize_crops(data: CropSet, size: int) -> CropSet:
    """The same crops resampled to ``size`` x ``size`` (area averaging when shrinking), the
    stage-2 target pixels moved with them. For comparing crop sizes on one dataset; a model for
    use is trained on crops cut at its own size."""
    import torch
    import torch.nn.functional as F

    s = data.crop_size
    if size == s:
        return data
    x = torch.from_numpy(data.crops.astype(np.float32))
    mode = "area" if size < s else "bilinear"
    y = F.interpolate(x, size=(size, size), mode=mode).numpy().astype(np.float16)
    uv = None
    if data.target_uv is not None:
        scaled = (data.target_uv.astype(np.float64) + 0.5) * size / s - 0.5  # pixel centres to pixel centres
        uv = np.clip(scaled, 0, size - 1).astype(np.float32)
    return CropSet(crops=y, scene=data.scene, part=data.part, label=data.label, target_uv=uv)
