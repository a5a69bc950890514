"""Learnable synthetic crops for training tests: a bar across the centre means feasible, and a
bright 3x3 blob marks the stage-2 target pixel."""

from __future__ import annotations

import numpy as np

from model.data import CropSet


def synthetic_crops(n: int = 240, size: int = 16, scenes: int = 12, seed: int = 0) -> CropSet:
    rng = np.random.default_rng(seed)
    crops = rng.normal(0.0, 0.1, size=(n, 1, size, size)).astype(np.float32)
    label = rng.integers(0, 2, n).astype(np.uint8)
    mid = size // 2
    crops[label == 1, 0, mid - 2 : mid + 2, :] += 1.0
    uv = rng.integers(2, size - 2, size=(n, 2)).astype(np.int16)
    rows = uv[:, 1, None, None] + np.arange(-1, 2)[None, :, None]
    cols = uv[:, 0, None, None] + np.arange(-1, 2)[None, None, :]
    crops[np.arange(n)[:, None, None], 0, rows, cols] += 2.0
    scene = np.array([f"scene-{i % scenes:03d}" for i in range(n)])
    part = np.array(["tee" if i % 2 else "plate" for i in range(n)])
    return CropSet(crops=crops.astype(np.float16), scene=scene, part=part, label=label, target_uv=uv)


def write_dataset(folder, data: CropSet, crop: dict, gripper: dict, shards: int = 2) -> None:
    """Write ``data`` in the dataset-folder format of :mod:`model.data`."""
    import json
    from pathlib import Path

    folder = Path(folder)
    (folder / "stage1").mkdir(parents=True, exist_ok=True)
    (folder / "stage2").mkdir(parents=True, exist_ok=True)
    (folder / "meta.json").write_text(
        json.dumps({"crop": crop, "gripper": gripper, "parts": ["tee", "plate"], "seed": 0})
    )
    for k, index in enumerate(np.array_split(np.arange(len(data)), shards)):
        common = {
            "crops": data.crops[index],
            "scene": data.scene[index].astype("<U64"),
            "part": data.part[index].astype("<U32"),
        }
        np.savez(folder / "stage1" / f"shard-{k:05d}.npz", label=data.label[index], **common)
        np.savez(folder / "stage2" / f"shard-{k:05d}.npz", target_uv=data.target_uv[index], **common)
