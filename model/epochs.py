"""The pieces of one training epoch, used by the one epoch loop (:func:`model.loop.run_epochs`)
that one process (:func:`model.train.train_stage`) and a DDP rank
(:func:`model.distributed.train_stage1_ddp`) share, and by their set-up.

- what trains: :func:`trainable_parameters` (stage 1: extractor + quality head; stage 2: the pose
  decoder) and :func:`make_optimizer`;
- the order of an epoch: :func:`epoch_order` (shuffled; stage 1 with negative subsampling) and
  :func:`negative_share` (the share of infeasible crops an epoch sees, for the prior shift);
- a step: :func:`lr_factor` (the schedule) and :func:`flip_batch` (grasp-preserving flips);
- after an epoch: :func:`validation_score` (higher is better), :func:`stalled_epochs` /
  :func:`patience_spent` (early stopping), :func:`numeric_metrics` and :func:`describe_epoch`
  (the history row and its log line).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from model.net import GraspNet
from model.train_config import TrainConfig


def trainable_parameters(net: GraspNet, stage: int) -> list[torch.nn.Parameter]:
    """Freeze every parameter of ``net``, then unfreeze and return those ``stage`` trains
    (1: feature extractor and quality head; 2: pose decoder, and its own extractor when it has one)."""
    for p in net.parameters():
        p.requires_grad_(False)
    if stage == 1:
        parts: list[torch.nn.Module] = [net.extractor, net.quality_head]
    else:
        parts = [net.pose_decoder] + ([net.pose_extractor] if net.pose_extractor is not None else [])
    params = [p for m in parts for p in m.parameters()]
    for p in params:
        p.requires_grad_(True)
    return params


def set_train_modes(net: GraspNet, config: TrainConfig) -> None:
    """Train mode for what ``config`` trains: stage 2 keeps the extractor and the quality head in
    eval mode (frozen, their batch-norm statistics too); stage 1 with ``batchnorm="frozen"`` keeps
    every batch-norm layer of the extractor in eval mode (the starting network's statistics)."""
    net.train()
    if config.stage == 2:
        net.extractor.eval()
        net.quality_head.eval()
    elif config.batchnorm == "frozen":
        for module in net.extractor.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.eval()


def make_optimizer(config: TrainConfig, params: list[torch.nn.Parameter]) -> torch.optim.Optimizer:
    """SGD (with ``momentum``) or AdamW over ``params`` at ``config.lr`` with ``config.weight_decay``."""
    if config.optimizer == "sgd":
        return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)


def lr_factor(config: TrainConfig, step: int, steps_per_epoch: int) -> float:
    """The multiplier of ``config.lr`` at global ``step`` (0-based, counted over every epoch).

    ``constant``: 1. ``cosine``: a linear warm-up over min(one epoch, a tenth of the run + 1 step),
    then cosine decay from 1 to 0.05 at the last step of ``config.epochs``.
    """
    if config.schedule == "constant":
        return 1.0
    total = max(1, config.epochs * steps_per_epoch)
    warm = min(steps_per_epoch, total // 10 + 1)
    if step < warm:
        return (step + 1) / warm
    t = (step - warm) / max(1, total - warm)
    return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, t)))


def epoch_order(config: TrainConfig, labels: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Indices (int64) into the training crops for one epoch, shuffled by ``generator``.

    labels: (N,) stage-1 labels in {0, 1} (stage 2: its (N, 2) targets; only the length is used).
    Stage 1 with ``negatives_per_positive``: every positive and a fresh random draw of
    :func:`negative_share`'s share of the negatives; otherwise a permutation of all N.
    """
    n = len(labels)
    if config.stage != 1 or config.negatives_per_positive is None:
        return torch.randperm(n, generator=generator)
    pos = torch.nonzero(labels > 0.5).squeeze(1)
    neg = torch.nonzero(labels <= 0.5).squeeze(1)
    keep = _negatives_kept(config, len(pos), len(neg))
    chosen = torch.cat([pos, neg[torch.randperm(len(neg), generator=generator)[:keep]]])
    return chosen[torch.randperm(len(chosen), generator=generator)]


def _negatives_kept(config: TrainConfig, n_pos: int, n_neg: int) -> int:
    """How many of ``n_neg`` infeasible crops one epoch draws (all of them without subsampling)."""
    if config.stage != 1 or config.negatives_per_positive is None:
        return n_neg
    return min(n_neg, max(1, math.ceil(config.negatives_per_positive * max(n_pos, 1))))


def negative_share(config: TrainConfig, labels: np.ndarray) -> float:
    """The share of infeasible crops one epoch uses (1.0 without subsampling); labels: (N,) in {0, 1}."""
    n_pos = int((labels > 0).sum())
    n_neg = len(labels) - n_pos
    if n_neg == 0:
        return 1.0
    return _negatives_kept(config, n_pos, n_neg) / n_neg


def flip_batch(
    crops: torch.Tensor, target_uv: torch.Tensor | None, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Random grasp-preserving flips per crop: mirror u, mirror v (both together = 180° rotation).

    crops: (B, C, S, S); target_uv: (B, 2) (col, row) in crop pixels, or None -> flipped copies.
    """
    b, s = crops.shape[0], crops.shape[-1]
    flip_u = torch.rand(b, generator=generator) < 0.5
    flip_v = torch.rand(b, generator=generator) < 0.5
    out = crops.clone()
    out[flip_u] = out[flip_u].flip(-1)
    out[flip_v] = out[flip_v].flip(-2)
    if target_uv is None:
        return out, None
    uv = target_uv.clone()
    uv[flip_u, 0] = s - 1 - uv[flip_u, 0]
    uv[flip_v, 1] = s - 1 - uv[flip_v, 1]
    return out, uv


def validation_score(stage: int, metrics: dict[str, Any]) -> float:
    """Higher is better: AP for stage 1; stage 2 minus the mean approach-angle error in degrees
    (minus the mean peak error in pixels when the angle cannot be computed); -inf when missing."""
    if stage == 1:
        value = metrics.get("average_precision", float("nan"))
    elif "angle_error_deg_mean" in metrics:
        value = -metrics["angle_error_deg_mean"]
    else:
        value = -metrics.get("peak_error_px_mean", float("nan"))
    return -math.inf if value is None or math.isnan(value) else float(value)


def stalled_epochs(history: list[dict[str, Any]]) -> int:
    """Epochs since the last one that improved the validation score (``best`` in the history rows)."""
    for back, row in enumerate(reversed(history)):
        if row.get("best", True):
            return back
    return len(history)


def patience_spent(history: list[dict[str, Any]], config: TrainConfig) -> bool:
    """Early stopping's test: ``config.patience`` epochs in a row without a better score (never without patience)."""
    return config.patience is not None and stalled_epochs(history) >= config.patience


def numeric_metrics(metrics: dict[str, Any]) -> dict[str, float]:
    """The int / float entries of ``metrics`` as floats (what an epoch's history row keeps)."""
    return {k: float(v) for k, v in metrics.items() if isinstance(v, int | float)}


def describe_epoch(stage: int, row: dict[str, Any]) -> str:
    """An epoch's log line: ``stage S epoch K: train_loss=... average_precision=...`` (the keys present)."""
    if stage == 1:
        keys = ("train_loss", "average_precision", "roc_auc", "accuracy_at_0_5")
    else:
        keys = ("train_loss", "peak_error_px_mean", "angle_error_deg_mean")
    parts = [f"{k}={row[k]:.4f}" for k in keys if k in row]
    return f"stage {stage} epoch {row['epoch']}: " + " ".join(parts)
