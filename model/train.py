"""The two training stages of the grasp CNN.

Stage 1 trains the feature extractor and the quality head on feasible / infeasible crops with the
focal loss. Stage 2 freezes the extractor (weights and batch-norm statistics) and trains the pose
decoder on one-positive-pixel maps with the focal loss scaled by 1000, its last bias starting at
the prior 1 / S² (:meth:`model.net.PoseDecoder.init_prior`).

Two named configurations per stage (:func:`named_config`):

- ``paper``: the paper's recipe (SGD, lr 1e-3, no momentum, 30 / 40 epochs, batch 2 / 1,
  constant rate, no augmentation). On 2 CPU cores a step of batch 1-2 is dominated by per-call
  overhead, so it runs at a few dozen crops per second: kept as the reference, not for everyday use.
- ``default``: AdamW (lr 2e-3, weight decay 1e-4), cosine decay with a short warm-up, flips
  that keep the grasp (the crop is symmetric under 180° rotation and under the mirrors along and
  across the closing axis; the stage-2 target pixel is flipped with it), and a time budget.
  Stage 1: batch 64, and each epoch sees every feasible crop with a fresh draw of 4 infeasible
  ones per feasible (synthetic heaps give only 2-5 % feasible candidates), the prior shifted back
  afterwards so probabilities refer to the real class balance. Stage 2: batch 16 (few feasible
  crops: more steps), and the penalty-reduced focal loss (sigma 2 px) about the one positive
  pixel. Why: large batches use the CPU's vector units far better than batch 1-2 (per-call
  overhead dominates there), Adam needs far fewer epochs than plain SGD at 1e-3, negative
  subsampling spends the few CPU minutes on informative crops, and the reduced penalty next to
  the label lets the decoder learn from a few thousand crops instead of 30,000 over 40 epochs.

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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from model.data import CropSet, split_by_scene
from model.loss import FocalLossConfig, heatmap_loss, quality_loss
from model.metrics import approach_metrics, quality_metrics
from model.net import GraspNet, pick_device
from store.errors import ConfigError
from store.write import atomic_file


@dataclass(frozen=True)
class TrainConfig:
    """One training stage's recipe; saved resolved in the checkpoint's JSON.

    optimizer: "sgd" or "adamw"; lr: learning rate; momentum: SGD momentum; weight_decay: L2 / decoupled decay.
    epochs: passes over the training split; batch_size: crops per step.
    schedule: "constant" or "cosine" (one warm-up epoch, then cosine decay to 5 % of lr).
    focal: the focal loss (alpha, gamma, scale).
    augment_flips: random 180° rotation and mirrors that keep the grasp.
    negatives_per_positive: stage 1: each epoch uses every feasible crop and a fresh random draw
        of at most this many infeasible crops per feasible one (None: all crops every epoch);
        the quality head's last bias is then shifted by log(kept share of infeasible crops), so
        probabilities refer to the full data's class balance again.
    target_sigma_px: stage 2: the penalty-reduced focal loss about the one positive pixel
        (:func:`model.loss.heatmap_loss`); 0 = the paper's plain focal loss.
    val_fraction: share of scenes held out; seed: weights, shuffling, augmentation, split.
    max_minutes: stop (resumably) after this much training time; None for no limit.
    patience: early stopping: stop once this many epochs in a row have not improved the validation
        score (stage 1: average precision; stage 2: mean approach-angle error, else mean peak
        error); the best epoch's weights are kept either way. None: run every epoch.
    threads: torch CPU threads; None: every core this process may use.
    """

    name: str
    stage: int
    optimizer: Literal["sgd", "adamw"] = "adamw"
    lr: float = 2e-3
    momentum: float = 0.0
    weight_decay: float = 1e-4
    epochs: int = 20
    batch_size: int = 64
    schedule: Literal["constant", "cosine"] = "cosine"
    focal: FocalLossConfig = field(default_factory=FocalLossConfig)
    augment_flips: bool = True
    negatives_per_positive: float | None = None
    target_sigma_px: float = 0.0
    val_fraction: float = 0.15
    seed: int = 0
    max_minutes: float | None = None
    patience: int | None = None
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.stage not in (1, 2):
            raise ConfigError(f"train config {self.name!r}: stage must be 1 or 2, got {self.stage!r}")
        if self.optimizer not in ("sgd", "adamw"):
            raise ConfigError(f"train config {self.name!r}: optimizer must be 'sgd' or 'adamw', got {self.optimizer!r}")
        if self.schedule not in ("constant", "cosine"):
            raise ConfigError(
                f"train config {self.name!r}: schedule must be 'constant' or 'cosine', got {self.schedule!r}"
            )
        positive = {"lr": self.lr, "epochs": self.epochs, "batch_size": self.batch_size}
        for key, value in positive.items():
            if not value > 0:
                raise ConfigError(f"train config {self.name!r}: {key} must be > 0, got {value!r}")
        if self.momentum < 0 or self.weight_decay < 0:
            raise ConfigError(f"train config {self.name!r}: momentum and weight_decay must be >= 0")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"train config {self.name!r}: val_fraction must be in [0, 1), got {self.val_fraction!r}")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise ConfigError(f"train config {self.name!r}: max_minutes must be > 0, got {self.max_minutes!r}")
        if self.negatives_per_positive is not None and self.negatives_per_positive <= 0:
            raise ConfigError(
                f"train config {self.name!r}: negatives_per_positive must be > 0, got {self.negatives_per_positive!r}"
            )
        if self.target_sigma_px < 0:
            raise ConfigError(f"train config {self.name!r}: target_sigma_px must be >= 0, got {self.target_sigma_px!r}")
        if self.patience is not None and (isinstance(self.patience, bool) or self.patience < 1):
            raise ConfigError(f"train config {self.name!r}: patience must be >= 1, got {self.patience!r}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"train config {self.name!r}: threads must be >= 1, got {self.threads!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def named_config(name: str, stage: int, **overrides: Any) -> TrainConfig:
    """The ``paper`` or ``default`` recipe of a stage, with field overrides (None values ignored)."""
    overrides = {k: v for k, v in overrides.items() if v is not None}
    scale = 1000.0 if stage == 2 else 1.0
    if name == "paper":
        base = TrainConfig(
            name="paper",
            stage=stage,
            optimizer="sgd",
            lr=1e-3,
            momentum=0.0,
            weight_decay=0.0,
            epochs=30 if stage == 1 else 40,
            batch_size=2 if stage == 1 else 1,
            schedule="constant",
            focal=FocalLossConfig(0.75, 2.0, scale),
            augment_flips=False,
        )
    elif name == "default":
        base = TrainConfig(
            name="default",
            stage=stage,
            optimizer="adamw",
            lr=2e-3,
            weight_decay=1e-4,
            epochs=20 if stage == 1 else 25,
            batch_size=64 if stage == 1 else 16,
            schedule="cosine",
            focal=FocalLossConfig(0.75, 2.0, scale),
            augment_flips=True,
            negatives_per_positive=4.0 if stage == 1 else None,
            target_sigma_px=2.0 if stage == 2 else 0.0,
            patience=4 if stage == 1 else 5,
        )
    else:
        raise ConfigError(f"unknown training configuration {name!r}; choose 'paper' or 'default'")
    try:
        return replace(base, **overrides)
    except TypeError as error:
        raise ConfigError(f"training configuration override: {error}") from None


def set_threads(threads: int | None) -> int:
    """Use ``threads`` torch threads (default: the cores this process may run on); returns the number."""
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    torch.set_num_threads(max(1, threads))
    return torch.get_num_threads()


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


def flip_batch(
    crops: torch.Tensor, target_uv: torch.Tensor | None, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Random grasp-preserving flips per crop: mirror u, mirror v (both together = 180° rotation).

    crops: (B, C, S, S); target_uv: (B, 2) (col, row) or None -> flipped copies.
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


def _lr_factor(config: TrainConfig, step: int, steps_per_epoch: int) -> float:
    if config.schedule == "constant":
        return 1.0
    total = max(1, config.epochs * steps_per_epoch)
    warm = min(steps_per_epoch, total // 10 + 1)
    if step < warm:
        return (step + 1) / warm
    t = (step - warm) / max(1, total - warm)
    return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, t)))


def _trainable(net: GraspNet, stage: int) -> list[torch.nn.Parameter]:
    for p in net.parameters():
        p.requires_grad_(False)
    parts = [net.extractor, net.quality_head] if stage == 1 else [net.pose_decoder]
    params = [p for m in parts for p in m.parameters()]
    for p in params:
        p.requires_grad_(True)
    return params


def _set_modes(net: GraspNet, stage: int) -> None:
    net.train()
    if stage == 2:
        net.extractor.eval()  # frozen: batch-norm statistics of stage 1 stay as they are
        net.quality_head.eval()


def _make_optimizer(config: TrainConfig, params: list[torch.nn.Parameter]) -> torch.optim.Optimizer:
    if config.optimizer == "sgd":
        return torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    return torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)


def _epoch_order(config: TrainConfig, labels: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Indices of one epoch, shuffled; stage 1 with ``negatives_per_positive``: every positive and a draw of negatives."""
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
    """The share of infeasible crops one epoch uses (1.0 without subsampling)."""
    n_pos = int((labels > 0).sum())
    n_neg = len(labels) - n_pos
    if n_neg == 0:
        return 1.0
    return _negatives_kept(config, n_pos, n_neg) / n_neg


def _batch_loss(
    net: GraspNet, stage: int, crops: torch.Tensor, targets: torch.Tensor, focal: FocalLossConfig, sigma_px: float = 0.0
) -> torch.Tensor:
    if stage == 1:
        return quality_loss(net.quality(crops), targets, focal)
    with torch.no_grad():
        features = net.extractor(crops)
    return heatmap_loss(net.pose_decoder(features), targets, focal, sigma_px)


@torch.inference_mode()
def predict_batched(
    net: GraspNet, crops: np.ndarray, stage: int, device: torch.device, batch_size: int = 256
) -> np.ndarray:
    """(N, C, S, S) crops -> stage 1: (N,) probabilities; stage 2: (N, S, S) heatmap logits."""
    net.eval()
    outputs = []
    for start in range(0, len(crops), batch_size):
        x = torch.from_numpy(np.ascontiguousarray(crops[start : start + batch_size], dtype=np.float32)).to(device)
        y = torch.sigmoid(net.quality(x)) if stage == 1 else net.heatmap(x)
        outputs.append(y.float().cpu().numpy())
    if not outputs:
        s = crops.shape[-1]
        return np.zeros((0,) if stage == 1 else (0, s, s), np.float32)
    return np.concatenate(outputs)


def evaluate(
    net: GraspNet, data: CropSet, stage: int, device: torch.device, metres_per_px: float | None, length_m: float | None
) -> dict[str, Any]:
    """Validation metrics of one stage on ``data`` (:mod:`model.metrics`)."""
    if len(data) == 0:
        return {"count": 0}
    if stage == 1:
        assert data.label is not None
        return quality_metrics(predict_batched(net, data.crops, 1, device), data.label)
    assert data.target_uv is not None
    return approach_metrics(predict_batched(net, data.crops, 2, device), data.target_uv, metres_per_px, length_m)


@torch.no_grad()
def recalibrate_batchnorm(
    net: GraspNet, crops: np.ndarray, device: torch.device, seed: int = 0, max_crops: int = 4096, batch_size: int = 256
) -> None:
    """Set every batch-norm layer's running statistics to the plain average over (a sample of) ``crops``.

    The exponential running averages lag behind weights that change quickly (Adam, few steps), and
    the global max pool of the quality head magnifies any shift; averaging the statistics of the
    final weights over the training crops ("precise BN") removes the gap between train and eval mode.
    """
    layers = [m for m in net.extractor.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    if not layers or len(crops) == 0:
        return
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.permutation(len(crops))[:max_crops])
    saved = [(m, m.momentum) for m in layers]
    for m in layers:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches below
    net.extractor.train()
    for start in range(0, len(pick), batch_size):
        x = torch.from_numpy(np.ascontiguousarray(crops[pick[start : start + batch_size]], dtype=np.float32))
        net.extractor(x.to(device))
    for m, momentum in saved:
        m.momentum = momentum
    net.eval()


def _score(stage: int, metrics: dict[str, Any]) -> float:
    """Higher is better: AP for stage 1; stage 2 minus the mean approach-angle error (minus the mean
    peak error when the angle cannot be computed)."""
    if stage == 1:
        value = metrics.get("average_precision", float("nan"))
    elif "angle_error_deg_mean" in metrics:
        value = -metrics["angle_error_deg_mean"]
    else:
        value = -metrics.get("peak_error_px_mean", float("nan"))
    return -math.inf if value is None or math.isnan(value) else float(value)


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
    params = _trainable(net, stage)
    if stage == 2:
        net.pose_decoder.init_prior(net.config.crop_size**2)
    optimizer = _make_optimizer(config, params)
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
    stopped_early = bool(history) and _patience_spent(history, config)
    epoch = start_epoch
    for epoch in range(start_epoch, start_epoch if stopped_early else config.epochs):
        generator = torch.Generator().manual_seed(config.seed * 100_003 + epoch)
        order = _epoch_order(config, labels, generator)
        _set_modes(net, stage)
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
            factor = _lr_factor(config, epoch * steps_per_epoch + step, steps_per_epoch)
            for group in optimizer.param_groups:
                group["lr"] = config.lr * factor
            loss = _batch_loss(net, stage, crops.to(device), targets.to(device), config.focal, config.target_sigma_px)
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
        if stage == 1:
            recalibrate_batchnorm(net, train_set.crops, device, seed=config.seed + epoch)
        metrics = evaluate(net, val_set, stage, device, metres_per_px, length_m)
        row = {"epoch": epoch + 1, "train_loss": total / max(seen, 1), "crops": seen, **_flat(metrics)}
        history.append(row)
        score = _score(stage, metrics)
        improved = score > best_score or best_state is None
        if improved:
            best_score = score
            best_state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        row["best"] = float(improved)
        if state_path is not None and not out_of_time:
            _save_state(state_path, net, optimizer, config, epoch + 1, history, best_score, best_state)
        if log:
            log(_describe_row(stage, row))
        if out_of_time:
            finished = False
            break
        if _patience_spent(history, config) and len(val_set):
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
    metrics = evaluate(net, val_set, stage, device, metres_per_px, length_m)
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


def stalled_epochs(history: list[dict[str, Any]]) -> int:
    """Epochs since the last one that improved the validation score (``best`` in the history rows)."""
    for back, row in enumerate(reversed(history)):
        if row.get("best", True):
            return back
    return len(history)


def _patience_spent(history: list[dict[str, Any]], config: TrainConfig) -> bool:
    """Early stopping's test: ``config.patience`` epochs in a row without a better score (never without patience)."""
    return config.patience is not None and stalled_epochs(history) >= config.patience


def _flat(metrics: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in metrics.items() if isinstance(v, int | float)}


def _describe_row(stage: int, row: dict[str, Any]) -> str:
    if stage == 1:
        keys = ("train_loss", "average_precision", "roc_auc", "accuracy_at_0_5")
    else:
        keys = ("train_loss", "peak_error_px_mean", "angle_error_deg_mean")
    parts = [f"{k}={row[k]:.4f}" for k in keys if k in row]
    return f"stage {stage} epoch {row['epoch']}: " + " ".join(parts)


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
