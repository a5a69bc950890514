"""A temporary label database over small box scenes written to disk, and a tiny checkpoint.

Used by the retrain, failure-mode, export and ``binpick retrain`` tests. Each scene is a
320 x 256 depth PNG (with its JSON sidecar) of a box on a floor (``tests.annotator.synthetic``);
its first half of candidates grip across the box (labelled feasible by operator ``ana``), the
rest span beyond it (labelled infeasible).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.checkpoint import Checkpoint, save_checkpoint
from model.crops import CropConfig
from model.net import NetConfig, build_net
from store.candidates import Candidates
from store.db import LabelStore
from store.read import read_scene
from store.write import write_depth_png
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene

TINY_NET = NetConfig(crop_size=16, widths=(2, 2, 4, 4), dense=(8, 8))
TINY_CROP = CropConfig.for_gripper(GRIPPER.opening_max_m, size_px=16)


@dataclass
class LabelledDb:
    store: LabelStore
    path: Path
    scene_paths: list[Path]
    candidates: list[Candidates]


def tiny_checkpoint(folder: Path, seed: int = 0, stages: tuple[int, ...] = (1, 2)) -> Path:
    net = build_net(TINY_NET, seed=seed)
    save_checkpoint(
        Checkpoint(net=net, crop=TINY_CROP.to_dict(), gripper=GRIPPER.to_dict(), stages=list(stages)), folder
    )
    return folder


def add_box_scene(store: LabelStore, folder: Path, seed: int, per_scene: int = 12) -> tuple[Path, Candidates]:
    """Write box scene ``seed`` as ``folder/box-<seed>.png`` and add it with its candidates (unlabelled)."""
    path = folder / f"box-{seed}.png"
    write_depth_png(path, box_scene(seed), depth_scale_m=0.0001)
    scene = read_scene(path)
    store.add_scene(scene)
    candidates = box_candidates(scene, per_scene)
    store.add_candidates(candidates)
    return path, candidates


def labelled_db(folder: Path, scenes: int = 4, per_scene: int = 12, label: bool = True) -> LabelledDb:
    """``scenes`` box scenes on disk under ``folder`` and a database ``folder/labels.db`` holding them."""
    folder.mkdir(parents=True, exist_ok=True)
    store = LabelStore.open(folder / "labels.db")
    paths, all_candidates = [], []
    for seed in range(scenes):  # a loop over scenes
        path, candidates = add_box_scene(store, folder, seed, per_scene)
        if label:
            labels = np.where(np.arange(per_scene) < per_scene // 2, "feasible", "infeasible")
            store.append_labels(candidates.ids, labels, "ana", source="human")
        paths.append(path)
        all_candidates.append(candidates)
    return LabelledDb(store, folder / "labels.db", paths, all_candidates)
