"""The two training stages of the grasp CNN.

Stage 1 trains the feature extractor and the quality head on feasible / infeasible crops with the
focal loss. Stage 2 freezes the extractor (weights and batch-norm statistics) and trains the pose
decoder on one-positive-pixel maps with the focal loss scaled by 1000, its last bias starting at
the prior 1 / S² (:meth:`model.net.PoseDecoder.init_prior`).

The recipe of a stage is a :class:`model.train_config.TrainConfig` (``paper`` and ``default``:
:func:`model.train_config.named_config`); the per-epoch pieces shared with the DDP loop are in
:mod:`model.epochs`, the validation in :mod:`model.validation`, the device and threads in
:mod:`model.device`.

Validation is split by scene (:func:`model.data.split_by_scene`). Each epoch writes a resumable
state (``train-stage{N}.pt``, tensors only, read back with ``weights_only=True``); the weights of
the best validation epoch are kept. Seeds fix initialisation, shuffling and augmentation.
"""

from __future__ import annotations

import os

# Before torch starts its OpenMP pool: threads that sleep instead of spinning when they wait. On a
# small shared CPU the spinning default made convolutions 2-4x slower under load (measured).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from model.data import CropSet, split_by_scene
from model.device import pick_device, set_threads
from model.epochs import (
    describe_epoch,
    epoch_order,
    flip_batch,
    lr_factor,
    make_optimizer,
    negative_share,
    numeric_metrics,
    patience_spent,
    set_train_modes,
    trainable_parameters,
    validation_score,
)
from model.loss import heatmap_loss, heatmap_softmax_loss, quality_loss
from model.net import GraspNet
from model.train_config import TrainConfig
from model.validation import evaluate, recalibrate_batchnorm
from store.errors import ConfigError
from store.write import atomic_file


@dataclass
class StageResult:
    """What a stage produced: validation metrics of the kept weights, per-epoch history, data split."""

    metrics: dict[str, Any]
    history: list[dict[str, Any]]
    split: dict[str, Any]
    epochs_done: int
    finished: bool
    seconds: float
    stopped_early: bool = False


def _batch_loss(net: GraspNet, config: TrainConfig, crops: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    if config.stage == 1:
        return quality_loss(net.quality(crops), targets, config.focal)
    if net.pose_extractor is None:
        with torch.no_grad():
            features = net.extractor(crops)
    else:
        features = net.pose_extractor(crops)
    logits = net.pose_decoder(features)
    if config.heatmap_loss == "softmax":
        return heatmap_softmax_loss(logits, targets, config.target_sigma_px)
    return heatmap_loss(logits, targets, config.focal, config.target_sigma_px)


def train_stage(
    net: GraspNet,
    data: CropSet,
    config: TrainConfig,
    state_path: Path | None = None,
    resume: bool = False,
    device: torch.device | None = None,
    progress: bool = True,
    metres_per_px: float | None = None,
    length_m: float | None = None,
    log: Callable[[str], None] | None = None,
) -> StageResult:
    """Train ``net`` in place for ``config.stage`` on ``data`` and return validation metrics.

    state_path: where the per-epoch resumable state goes (``None``: nowhere); with ``resume`` and
    an existing state, training goes on from its last finished epoch with the same split,
    optimiser state and schedule. metres_per_px / length_m: for the stage-2 angle metric.
    """
    stage = config.stage
    if data.crop_size != net.config.crop_size:
        raise ConfigError(f"data crops are {data.crop_size} px, the network's crop_size is {net.config.crop_size}")
    if data.channels != net.config.in_channels:
        raise ConfigError(f"data crops have {data.channels} channel(s), the network takes {net.config.in_channels}")
    if (stage == 1 and data.label is None) or (stage == 2 and data.target_uv is None):
        raise ConfigError(f"data has no labels for stage {stage}")
    device = device or pick_device()
    set_threads(config.threads)
    net.to(device)
    train_idx, val_idx = split_by_scene(data.scene, config.val_fraction, config.seed)
    if len(train_idx) == 0:
        raise ConfigError("no training crops after the split by scene (too few scenes?)")
    train_set, val_set = data.subset(train_idx), data.subset(val_idx)
    split = {
        "train": train_set.describe(),
        "validation": val_set.describe(),
        "validation_scenes": sorted(set(val_set.scene.tolist()))[:50],
        "by": "scene",
    }
    if stage == 2 and config.pose_features == "own":
        net.own_pose_features()  # before a resumed state is loaded: it holds the pose extractor's weights
    params = trainable_parameters(net, stage)
    if stage == 2:
        net.pose_decoder.init_prior(net.config.crop_size**2)
    optimizer = make_optimizer(config, params)
    share = negative_share(config, train_set.label) if stage == 1 and train_set.label is not None else 1.0
    epoch_size = len(train_set)
    if share < 1.0 and train_set.label is not None:
        n_pos = int((train_set.label > 0).sum())
        epoch_size = n_pos + round(share * (len(train_set) - n_pos))
    steps_per_epoch = math.ceil(epoch_size / config.batch_size)
    start_epoch, history = 0, []
    best_score, best_state = -math.inf, None
    if resume and state_path is not None and state_path.exists():
        saved = torch.load(state_path, map_location="cpu", weights_only=True)
        if saved.get("config_name") != config.name or int(saved.get("stage", 0)) != stage:
            raise ConfigError(
                f"{state_path}: saved state is of config {saved.get('config_name')!r} stage {saved.get('stage')}, "
                f"not {config.name!r} stage {stage}"
            )
        net.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        start_epoch = int(saved["epoch"])
        history = _history_from_tensor(saved.get("history_keys"), saved.get("history"))
        best_score = float(saved.get("best_score", -math.inf))
        best_state = saved.get("best_model")
    if stage == 1:
        assert train_set.label is not None
        labels = torch.from_numpy(train_set.label.astype(np.float32))
    else:
        assert train_set.target_uv is not None
        labels = torch.from_numpy(train_set.target_uv.astype(np.float32))  # sub-pixel (the loss rounds)
    crops_all = torch.from_numpy(train_set.crops)
    started = time.perf_counter()
    budget_s = None if config.max_minutes is None else config.max_minutes * 60.0
    finished = True
    stopped_early = bool(history) and patience_spent(history, config)
    epoch = start_epoch
    for epoch in range(start_epoch, start_epoch if stopped_early else config.epochs):
        generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
        order = epoch_order(config, labels, generator)
        set_train_modes(net, config)
        total, seen = 0.0, 0
        bar = tqdm(
            range(steps_per_epoch),
            desc=f"stage {stage} epoch {epoch + 1}/{config.epochs}",
            disable=not progress,
            leave=False,
        )
        out_of_time = False
        for step in bar:
            index = order[step * config.batch_size : (step + 1) * config.batch_size]
            crops = crops_all[index].float()
            targets = labels[index]
            if config.augment_flips:
                crops, flipped = flip_batch(crops, targets if stage == 2 else None, generator)
                if flipped is not None:
                    targets = flipped
            factor = lr_factor(config, epoch * steps_per_epoch + step, steps_per_epoch)
            for group in optimizer.param_groups:
                group["lr"] = config.lr * factor
            loss = _batch_loss(net, config, crops.to(device), targets.to(device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(index)
            seen += len(index)
            if step % 10 == 0:
                bar.set_postfix(loss=f"{total / max(seen, 1):.4f}")
            if budget_s is not None and time.perf_counter() - started > budget_s:
                out_of_time = True
                break
        bar.close()
        if stage == 1 and config.batchnorm == "train":
            recalibrate_batchnorm(net, train_set.crops, device, seed=config.seed + epoch)
        elif net.pose_extractor is not None:
            recalibrate_batchnorm(net, train_set.crops, device, seed=config.seed + epoch, extractor=net.pose_extractor)
        metrics = evaluate(net, val_set, stage, device, metres_per_px, length_m, config.decode)
        row = {"epoch": epoch + 1, "train_loss": total / max(seen, 1), "crops": seen, **numeric_metrics(metrics)}
        history.append(row)
        score = validation_score(stage, metrics)
        improved = score > best_score or best_state is None
        if improved:
            best_score = score
            best_state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        row["best"] = float(improved)
        if state_path is not None and not out_of_time:
            _save_state(state_path, net, optimizer, config, epoch + 1, history, best_score, best_state)
        if log:
            log(describe_epoch(stage, row))
        if out_of_time:
            finished = False
            break
        if patience_spent(history, config) and len(val_set):
            stopped_early = True
            if log:
                log(
                    f"stage {stage}: early stop after epoch {epoch + 1} ({config.patience} epochs without a better score)"
                )
            break
    if best_state is not None and len(val_set):
        net.load_state_dict(best_state)
    if share < 1.0:
        with torch.no_grad():  # prior shift: the epochs saw only ``share`` of the infeasible crops
            last = net.quality_head.mlp[-1]
            assert isinstance(last, torch.nn.Linear) and last.bias is not None
            last.bias.add_(math.log(share))
    metrics = evaluate(net, val_set, stage, device, metres_per_px, length_m, config.decode)
    if share < 1.0:
        metrics["prior_correction_logit"] = math.log(share)
    done = len(history)
    return StageResult(
        metrics=metrics,
        history=history,
        split=split,
        epochs_done=done,
        finished=finished and (done >= config.epochs or stopped_early),
        stopped_early=stopped_early,
        seconds=time.perf_counter() - started,
    )


def _save_state(
    path: Path,
    net: GraspNet,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    epoch: int,
    history: list[dict[str, Any]],
    best_score: float,
    best_state: dict[str, torch.Tensor] | None,
) -> None:
    """Tensors, numbers and strings only, so ``torch.load(weights_only=True)`` reads it back."""
    keys = sorted({k for row in history for k in row})
    table = torch.tensor([[float(row.get(k, float("nan"))) for k in keys] for row in history], dtype=torch.float64)
    state = {
        "config_name": config.name,
        "stage": config.stage,
        "epoch": epoch,
        "model": net.state_dict(),
        "optimizer": optimizer.state_dict(),
        "history_keys": keys,
        "history": table,
        "best_score": best_score,
        "best_model": best_state,
    }
    with atomic_file(path) as tmp:
        torch.save(state, tmp)


def _history_from_tensor(keys: list[str] | None, table: torch.Tensor | None) -> list[dict[str, Any]]:
    if not keys or table is None:
        return []
    rows = []
    for values in table.tolist():
        row: dict[str, Any] = {k: v for k, v in zip(keys, values, strict=True) if not math.isnan(v)}
        if "epoch" in row:
            row["epoch"] = int(row["epoch"])
        rows.append(row)
    return rows
