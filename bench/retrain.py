"""Benchmarks of the retrain / report / export loop (``binpick bench --only retrain``).

On the committed sample scenes (four 1280 x 1024 synthetic Ensenso bins, about 1,600 sampled
candidates): a temporary database, ``labels`` candidates labelled by a seeded coin (30 %
feasible; the timings do not depend on what the labels say), a parent of the default network
shape (48 px crops, widths 8-16-32-64, fresh weights), then

- ``retrain_s_per_1000_labels``: a whole ``retrain`` (crops, ``epochs`` epochs, checkpoint,
  registration, scoring every candidate of the database) per 1,000 labels;
- ``train_epoch_s_per_1000_labels``: one training epoch per 1,000 labels (the part that grows
  with epochs);
- ``score_all_s``: scoring and storing every candidate of the database with the new version;
- ``report_s_per_1000_labels``: ``failure_report`` over every labelled candidate (scope "all");
- ``export_npz_s_per_1000_labels`` and ``export_cornell_s_per_1000_labels``.

JSON: ``{"retrain": {...}}``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_scenes"


def _database(folder: Path, labels: int, seed: int = 0) -> tuple[Any, int]:
    from model.gripper import Gripper
    from model.grippers import default_gripper_file
    from model.sampling import SamplerConfig, sample_candidates
    from store.db import LabelStore
    from store.read import read_scene

    gripper = Gripper.load(default_gripper_file())
    store = LabelStore.open(folder / "bench.db", synchronous="NORMAL")
    ids = []
    for path in sorted(SAMPLES.glob("*-00000.tif")):  # a loop over scenes
        scene = read_scene(path)
        store.add_scene(scene)
        candidates = sample_candidates(scene, gripper, SamplerConfig())
        store.add_candidates(candidates)
        ids.append(candidates.ids)
    every = np.concatenate(ids)
    rng = np.random.default_rng(seed)
    chosen = rng.permutation(every)[: min(labels, len(every))]
    values = np.where(rng.random(len(chosen)) < 0.3, "feasible", "infeasible")
    store.append_labels(chosen, values, "bench", source="human")
    return store, len(every)


def _parent(folder: Path) -> Path:
    from model.checkpoint import Checkpoint, save_checkpoint
    from model.crops import TRAINING_CROP_MARGIN, CropConfig
    from model.gripper import Gripper
    from model.grippers import default_gripper_file
    from model.net import NetConfig, build_net

    gripper = Gripper.load(default_gripper_file())
    crop = CropConfig.for_gripper(gripper.opening_max_m, size_px=48, margin=TRAINING_CROP_MARGIN)
    net = build_net(NetConfig(crop_size=48), seed=0)
    return save_checkpoint(
        Checkpoint(net=net, crop=crop.to_dict(), gripper=gripper.to_dict(), stages=[1, 2]), folder / "parent"
    )


def run(quick: bool = False) -> dict[str, Any]:
    from annotator.export import export_cornell, export_crops
    from annotator.failure_modes import failure_report
    from annotator.retrain import RetrainConfig, retrain, retrain_recipe
    from model.checkpoint import read_meta
    from model.crops import CropConfig

    labels = 300 if quick else 1000
    epochs = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="binpick-bench-retrain-") as tmp:
        folder = Path(tmp)
        store, candidates = _database(folder, labels)
        parent = _parent(folder)
        labelled = min(labels, candidates)
        per_k = 1000.0 / labelled
        result = retrain(
            store, folder / "m1", parent, RetrainConfig(train=retrain_recipe(epochs=epochs, batch_size=64))
        )
        train_share = result.split["train"]["crops"] / labelled
        t0 = time.perf_counter()
        report = failure_report(store, folder / "m1", scope="all")
        t1 = time.perf_counter()
        crop = CropConfig.from_dict(read_meta(folder / "m1")["crop"])
        export_crops(store, folder / "npz", crop)
        t2 = time.perf_counter()
        export_cornell(store, folder / "cornell")
        t3 = time.perf_counter()
        store.close()
    return {
        "retrain": {
            "labels": labelled,
            "candidates": candidates,
            "epochs": epochs,
            "crop_px": 48,
            "retrain_s_per_1000_labels": round(result.seconds["total"] * per_k, 2),
            "train_epoch_s_per_1000_labels": round(result.seconds["train"] / epochs / train_share * per_k, 2),
            "crops_s_per_1000_labels": round(result.seconds["crops"] * per_k, 2),
            "score_all_s": round(result.seconds["score"], 2),
            "report_s_per_1000_labels": round((t1 - t0) * per_k, 2),
            "report_candidates": len(report.score),
            "export_npz_s_per_1000_labels": round((t2 - t1) * per_k, 2),
            "export_cornell_s_per_1000_labels": round((t3 - t2) * per_k, 2),
        }
    }


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))
