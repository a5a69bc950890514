"""The one epoch loop of a training stage, for one process and for one rank of a DDP group.

:func:`model.train.train_stage` (one process) and :func:`model.distributed.train_stage1_ddp`
(one rank of several) both call :func:`split_for_training` and :func:`run_epochs`: the split by
scene, the epoch size (with negative subsampling), the learning-rate schedule, the best epoch's
weights, early stopping, the time budget and the prior shift are done here once. What differs is
a :class:`Steps`: the loss of a step (the whole batch, or this rank's slice of it through DDP,
which averages the gradients), the cross-rank reduce of the epoch's loss and of the stop
decisions, and which process scores the validation scenes (every one alone; rank 0 in a group).

Two behaviours of the one-process loop that a rank does not share are kept as fields of
:class:`Steps` (see there): the time budget checked after every step rather than at the end of
an epoch, and the pose extractor's batch-norm recalibration in a frozen stage-1 fine-tune.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from model.data import CropSet, split_by_scene
from model.epochs import (
    describe_epoch,
    epoch_order,
    flip_batch,
    lr_factor,
    negative_share,
    numeric_metrics,
    patience_spent,
    set_train_modes,
    validation_score,
)
from model.loss import heatmap_loss, heatmap_softmax_loss, quality_loss
from model.net import GraspNet
from model.train_config import TrainConfig
from model.train_state import ResumePoint, save_state
from model.validation import evaluate, recalibrate_batchnorm
from store.errors import ConfigError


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


@dataclass(frozen=True)
class TrainingSplit:
    """The crops of a stage split by scene (:func:`model.data.split_by_scene`) and its description
    (``train`` / ``validation``: :meth:`model.data.CropSet.describe`, ``validation_scenes``: the
    first 50 held-out scene ids, ``by``: ``"scene"``)."""

    train: CropSet
    validation: CropSet
    record: dict[str, Any]


def split_for_training(data: CropSet, config: TrainConfig) -> TrainingSplit:
    """Split ``data`` by scene with ``config.val_fraction`` and ``config.seed``; refuses an empty training side."""
    train_idx, val_idx = split_by_scene(data.scene, config.val_fraction, config.seed)
    if len(train_idx) == 0:
        raise ConfigError("no training crops after the split by scene (too few scenes?)")
    train_set, val_set = data.subset(train_idx), data.subset(val_idx)
    record = {
        "train": train_set.describe(),
        "validation": val_set.describe(),
        "validation_scenes": sorted(set(val_set.scene.tolist()))[:50],
        "by": "scene",
    }
    return TrainingSplit(train_set, val_set, record)


def stage_loss(net: GraspNet, config: TrainConfig, crops: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """The mean loss of a batch in ``config.stage``.

    crops: (B, C, S, S) float32; targets: stage 1 (B,) labels in {0, 1}, stage 2 (B, 2) sub-pixel
    (col, row) crop pixels. Stage 2 reads the frozen quality extractor's features (no gradient)
    or the decoder's own extractor (trained with it).
    """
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


def _local_mean(total: float, seen: int) -> float:
    return total / max(seen, 1)


def _as_is(flag: bool) -> bool:
    return flag


@dataclass(frozen=True)
class Steps:
    """What differs between one process and one rank of a DDP group: the step and the reduce.

    loss: (B, C, S, S) float32 crops and their targets (on the CPU, already cut to ``rows``) ->
        the scalar loss on the training device; its backward fills the gradients.
    rows: the rows of a batch of B this process trains on (indices), or None to sit the step out
        (a rank when B < world); ``rows`` None: the whole batch.
    reduce_loss: (sum of loss x rows, rows) of this process's epoch -> the epoch's mean training loss.
    agree: a stop decision (early stop, time up) of the scoring process, told to every process.
    processes: how many processes train (an epoch's ``crops`` counts all of theirs).
    scores: this process scores the validation scenes, keeps the best epoch, logs and decides.
    budget_each_step: the time budget (``max_minutes``) is checked after every step (one process:
        it stops mid-epoch and that epoch is not saved) rather than at the end of each epoch
        before the last (ranks stop together).
    pose_extractor_in_stage1: after each epoch of a stage-1 run with frozen batch norm, the pose
        decoder's own extractor (when the network has one) has its statistics recalibrated over
        the training crops as in stage 2; the one-process loop always did, a DDP rank never did
        (kept as it was, so results do not change).
    """

    loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    rows: Callable[[int], torch.Tensor | None] | None = None
    reduce_loss: Callable[[float, int], float] = _local_mean
    agree: Callable[[bool], bool] = _as_is
    processes: int = 1
    scores: bool = True
    budget_each_step: bool = True
    pose_extractor_in_stage1: bool = True

    @classmethod
    def one_process(cls, net: GraspNet, config: TrainConfig, device: torch.device) -> Steps:
        """Every row of every batch, :func:`stage_loss` on ``device``, nothing to reduce."""
        return cls(loss=lambda crops, targets: stage_loss(net, config, crops.to(device), targets.to(device)))


@dataclass
class _Progress:
    """The running state of the epochs: history rows, the best score and its weights."""

    history: list[dict[str, Any]]
    best_score: float
    best_state: dict[str, torch.Tensor] | None
    finished: bool = True
    stopped_early: bool = False
    started: float = field(default_factory=time.perf_counter)


def _epoch_steps(config: TrainConfig, train_set: CropSet) -> tuple[float, int]:
    """(share of the infeasible crops an epoch sees, steps per epoch) of the training crops."""
    share = negative_share(config, train_set.label) if config.stage == 1 and train_set.label is not None else 1.0
    epoch_size = len(train_set)
    if share < 1.0 and train_set.label is not None:
        n_pos = int((train_set.label > 0).sum())
        epoch_size = n_pos + round(share * (len(train_set) - n_pos))
    return share, math.ceil(epoch_size / config.batch_size)


def _targets(train_set: CropSet, stage: int) -> torch.Tensor:
    """Stage 1: (N,) float32 labels; stage 2: (N, 2) float32 sub-pixel targets (the loss rounds)."""
    if stage == 1:
        assert train_set.label is not None
        return torch.from_numpy(train_set.label.astype(np.float32))
    assert train_set.target_uv is not None
    return torch.from_numpy(train_set.target_uv.astype(np.float32))


def _over_budget(progress: _Progress, config: TrainConfig) -> bool:
    return config.max_minutes is not None and time.perf_counter() - progress.started > config.max_minutes * 60.0


def run_epochs(
    net: GraspNet,
    split: TrainingSplit,
    config: TrainConfig,
    optimizer: torch.optim.Optimizer,
    steps: Steps,
    device: torch.device,
    start: ResumePoint | None = None,
    state_path: Path | None = None,
    progress: bool = False,
    metres_per_px: float | None = None,
    length_m: float | None = None,
    log: Callable[[str], None] | None = None,
) -> StageResult:
    """Train ``net`` in place from ``start`` (default: the first epoch) to ``config.epochs``.

    optimizer: over the parameters the stage trains (:func:`model.epochs.make_optimizer`);
    state_path: where the scoring process writes the resumable state after each finished epoch
    (None: nowhere); metres_per_px / length_m: for the stage-2 angle metric. Returns the
    validation metrics of the kept weights (the best epoch's, the prior shifted back after
    negative subsampling); a process that does not score returns empty metrics and history.
    """
    stage = config.stage
    start = start or ResumePoint()
    train_set, val_set = split.train, split.validation
    share, steps_per_epoch = _epoch_steps(config, train_set)
    labels = _targets(train_set, stage)
    crops_all = torch.from_numpy(train_set.crops)
    run = _Progress(start.history, start.best_score, start.best_state)
    run.stopped_early = bool(run.history) and patience_spent(run.history, config)
    epoch = start.epoch
    for epoch in range(start.epoch, start.epoch if run.stopped_early else config.epochs):
        total, seen, out_of_time = _train_epoch(
            net, config, steps, optimizer, crops_all, labels, epoch, steps_per_epoch, run, progress
        )
        _recalibrate(net, config, steps, train_set.crops, device, epoch)
        row: dict[str, Any] = {"epoch": epoch + 1, "train_loss": steps.reduce_loss(total, seen)}
        row["crops"] = seen * steps.processes
        if steps.scores:
            _score_epoch(net, config, val_set, device, metres_per_px, length_m, row, run)
            if state_path is not None and not out_of_time:
                save_state(state_path, net, optimizer, config, epoch + 1, run.history, run.best_score, run.best_state)
            if log:
                log(describe_epoch(stage, row))
        if out_of_time:
            run.finished = False
            break
        if steps.agree(steps.scores and len(val_set) > 0 and patience_spent(run.history, config)):
            run.stopped_early = True
            if log:
                log(
                    f"stage {stage}: early stop after epoch {epoch + 1} ({config.patience} epochs without a better score)"
                )
            break
        if not steps.budget_each_step and steps.agree(_over_budget(run, config) and epoch + 1 < config.epochs):
            run.finished = False
            break
    metrics: dict[str, Any] = {}
    if steps.scores:
        metrics = _final_metrics(net, config, val_set, device, share, metres_per_px, length_m, run)
    done = len(run.history) if steps.scores else epoch + 1
    return StageResult(
        metrics=metrics,
        history=run.history,
        split=split.record,
        epochs_done=done,
        finished=run.finished and (done >= config.epochs or run.stopped_early),
        stopped_early=run.stopped_early,
        seconds=time.perf_counter() - run.started,
    )


def _train_epoch(
    net: GraspNet,
    config: TrainConfig,
    steps: Steps,
    optimizer: torch.optim.Optimizer,
    crops_all: torch.Tensor,
    labels: torch.Tensor,
    epoch: int,
    steps_per_epoch: int,
    run: _Progress,
    progress: bool,
) -> tuple[float, int, bool]:
    """One epoch's steps -> (sum of loss x rows, rows trained on, whether the time budget ran out
    mid-epoch). crops_all: (N, C, S, S) float16; labels: :func:`_targets` of the same rows."""
    generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
    order = epoch_order(config, labels, generator)
    set_train_modes(net, config)
    total, seen = 0.0, 0
    desc = f"stage {config.stage} epoch {epoch + 1}/{config.epochs}"
    bar = tqdm(range(steps_per_epoch), desc=desc, disable=not progress, leave=False)
    out_of_time = False
    for step in bar:
        index = order[step * config.batch_size : (step + 1) * config.batch_size]
        crops, targets = crops_all[index].float(), labels[index]
        if config.augment_flips:  # every rank draws the same flips from the same generator
            crops, flipped = flip_batch(crops, targets if config.stage == 2 else None, generator)
            if flipped is not None:
                targets = flipped
        if steps.rows is not None:
            mine = steps.rows(len(index))
            if mine is None:
                continue
            crops, targets = crops[mine], targets[mine]
        factor = lr_factor(config, epoch * steps_per_epoch + step, steps_per_epoch)
        for group in optimizer.param_groups:
            group["lr"] = config.lr * factor
        loss = steps.loss(crops, targets)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        total += float(loss.detach()) * len(targets)
        seen += len(targets)
        if step % 10 == 0:
            bar.set_postfix(loss=f"{total / max(seen, 1):.4f}")
        if steps.budget_each_step and _over_budget(run, config):
            out_of_time = True
            break
    bar.close()
    return total, seen, out_of_time


def _recalibrate(
    net: GraspNet, config: TrainConfig, steps: Steps, crops: np.ndarray, device: torch.device, epoch: int
) -> None:
    """After an epoch: the batch-norm statistics of what trained, over (a sample of) the training crops."""
    seed = config.seed + epoch
    if config.stage == 1 and config.batchnorm == "train":
        recalibrate_batchnorm(net, crops, device, seed=seed)
    elif net.pose_extractor is not None and (config.stage == 2 or steps.pose_extractor_in_stage1):
        recalibrate_batchnorm(net, crops, device, seed=seed, extractor=net.pose_extractor)


def _score_epoch(
    net: GraspNet,
    config: TrainConfig,
    val_set: CropSet,
    device: torch.device,
    metres_per_px: float | None,
    length_m: float | None,
    row: dict[str, Any],
    run: _Progress,
) -> None:
    """Add the validation metrics to the epoch's ``row``, append it to the history, keep the weights
    if the score improved (``row["best"]`` 1.0, else 0.0)."""
    metrics = evaluate(net, val_set, config.stage, device, metres_per_px, length_m, config.decode)
    row.update(numeric_metrics(metrics))
    run.history.append(row)
    score = validation_score(config.stage, metrics)
    improved = score > run.best_score or run.best_state is None
    if improved:
        run.best_score = score
        run.best_state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    row["best"] = float(improved)


def _final_metrics(
    net: GraspNet,
    config: TrainConfig,
    val_set: CropSet,
    device: torch.device,
    share: float,
    metres_per_px: float | None,
    length_m: float | None,
    run: _Progress,
) -> dict[str, Any]:
    """Load the best epoch's weights (when there are validation crops), shift the quality prior
    by log(share) after negative subsampling, and score the validation crops once more."""
    if run.best_state is not None and len(val_set):
        net.load_state_dict(run.best_state)
    if share < 1.0:
        with torch.no_grad():  # prior shift: the epochs saw only ``share`` of the infeasible crops
            last = net.quality_head.mlp[-1]
            assert isinstance(last, torch.nn.Linear) and last.bias is not None
            last.bias.add_(math.log(share))
    metrics = evaluate(net, val_set, config.stage, device, metres_per_px, length_m, config.decode)
    if share < 1.0:
        metrics["prior_correction_logit"] = math.log(share)
    return metrics
