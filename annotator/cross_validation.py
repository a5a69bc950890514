"""Cross-validation by scene: folds of whole scenes, and out-of-fold scores of every labelled crop
(what confident learning needs to find likely label errors among all labels)."""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from annotator.retrain import RetrainError
from store.errors import ConfigError


def scene_folds(scene_id: np.ndarray, folds: int, seed: int = 0) -> np.ndarray:
    """(N,) fold index in [0, k) per row, whole scenes per fold (k = min(folds, number of scenes)).

    Scenes are dealt round-robin in the order of a seeded hash of their ids, so fold sizes differ
    by at most one scene.
    """
    from store.candidates import hash_str64

    if folds < 2:
        raise ConfigError(f"folds must be >= 2, got {folds}")
    names, inverse = np.unique(scene_id, return_inverse=True)
    if len(names) < 2:
        raise RetrainError(f"cross-validation by scene needs at least 2 labelled scenes, got {len(names)}")
    key = np.array([hash_str64(f"{seed}:{s}") for s in names.tolist()], dtype=np.int64)  # a loop over scenes
    rank = np.empty(len(names), np.int64)
    rank[np.argsort(key, kind="stable")] = np.arange(len(names))
    return (rank % min(folds, len(names)))[inverse]


def out_of_fold_scores(
    parent: Path | str,
    crops: np.ndarray,
    labels: np.ndarray,
    scene_id: np.ndarray,
    folds: int = 5,
    epochs: int = 3,
    batch_size: int = 64,
    lr: float = 5e-4,
    seed: int = 0,
    threads: int | None = None,
    device: str | None = None,
    log: Callable[[str], None] | None = None,
) -> np.ndarray:
    """Scores of every row from a fine-tune of ``parent`` that never saw the row's scene.

    crops: (N, C, S, S) cut with the parent's crop configuration; labels: (N,) 0/1;
    scene_id: (N,). For each of the k folds (whole scenes, :func:`scene_folds`) the parent is
    fine-tuned on the other folds and scores this one: what confident learning needs to find
    label errors among all labels, not only a held-out split. NaN where a fold's training part
    held one class only (nothing to learn from). Returns (N,) float64.
    """
    from model.checkpoint import load_checkpoint
    from model.data import CropSet
    from model.device import pick_device
    from model.train import train_stage
    from model.train_config import named_config
    from model.validation import predict_batched

    fold = scene_folds(scene_id, folds, seed)
    parent_net = load_checkpoint(parent).net  # read once; each fold fine-tunes a copy
    k = int(fold.max()) + 1
    dev = pick_device(device)
    recipe = named_config("default", 1, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, threads=threads)
    recipe = replace(recipe, name="out-of-fold", val_fraction=0.0, negatives_per_positive=None)
    scores = np.full(len(labels), np.nan)
    for f in range(k):  # a loop over folds
        held, train = fold == f, fold != f
        if len(np.unique(labels[train])) < 2:
            continue
        net = copy.deepcopy(parent_net)
        data = CropSet(
            crops=crops[train],
            scene=scene_id[train],
            part=np.full(int(train.sum()), "labelled", dtype="<U8"),
            label=labels[train].astype(np.uint8),
        )
        train_stage(net, data, recipe, device=dev, progress=False)
        scores[held] = predict_batched(net, crops[held], 1, dev)
        if log:
            log(f"fold {f + 1}/{k}: {int(train.sum())} training crops, {int(held.sum())} scored")
    return scores
