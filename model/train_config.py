"""The training recipe of one stage of the grasp CNN (:class:`TrainConfig`) and its named presets.

Two named configurations per stage (:func:`named_config`):

- ``paper``: the paper's recipe (SGD, lr 1e-3, no momentum, 30 / 40 epochs, batch 2 / 1,
  constant rate, no augmentation). On 2 CPU cores a step of batch 1-2 is dominated by per-call
  overhead, so it runs at a few dozen crops per second: kept as the reference, not for everyday use.
- ``default``: AdamW (lr 2e-3, weight decay 1e-4), cosine decay with a short warm-up, flips
  that keep the grasp (the crop is symmetric under 180° rotation and under the mirrors along and
  across the closing axis; the stage-2 target pixel is flipped with it), and a time budget.
  Stage 1: batch 64, and each epoch sees every feasible crop with a fresh draw of 4 infeasible
  ones per feasible (synthetic heaps give only 2-5 % feasible candidates), the prior shifted back
  afterwards so probabilities refer to the real class balance. Stage 2: batch 32, the decoder
  with its own extractor (started from stage 1's), and the spatial-softmax loss against the
  sub-pixel target (a Gaussian of sigma 1 px), the dot read back as the map's per-axis median.
  Why: large batches use the CPU's vector units far better than batch 1-2 (per-call overhead
  dominates there), Adam needs far fewer epochs than plain SGD at 1e-3, negative subsampling
  spends the few CPU minutes on informative crops. Stage 2 measured on issue 10's labels (the
  same validation heaps): the per-pixel focal loss rounds the target to a pixel, which puts the
  analytic direction (the crop centre, 23.5 px, in 56 % of the labels) half a pixel off in both
  axes, and on the frozen quality features the decoder stayed behind the analytic direction
  (4.81 vs 4.18 deg mean); the softmax loss fixes the first, the own extractor the second (see
  models/default/README.md for the numbers).

The loop that follows a recipe is :func:`model.loop.run_epochs`, set up by
:func:`model.train.train_stage` (one process) or :func:`model.distributed.train_stage1_ddp` (one
rank of several).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

from model.approach import MEDIAN, PEAK
from model.loss import FocalLossConfig
from store.errors import ConfigError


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
    batchnorm: stage 1: "train", batch-norm statistics follow the training crops (and are
        recalibrated over them after each epoch), or "frozen", they stay as the starting network
        has them (a fine-tune on a few hundred labelled crops, which need not look like the scenes
        the model will score: the app's retrain from a parent).
    heatmap_loss: stage 2: "focal", the paper's per-pixel focal loss against one positive pixel
        (:func:`model.loss.heatmap_loss`; the dot read back as the refined peak), or "softmax",
        a cross-entropy of the map's spatial softmax against the sub-pixel target
        (:func:`model.loss.heatmap_softmax_loss`; the dot read back as the per-axis median).
    pose_features: stage 2: "shared", train the decoder on the frozen quality extractor's features
        (the paper), or "own", give the decoder its own extractor, started from stage 1's and
        trained with it (:class:`model.net.NetConfig` ``pose_features``).
    target_sigma_px: stage 2, focal: the penalty-reduced focal loss about the one positive pixel
        (0 = the paper's plain focal loss); softmax: the Gaussian target's sigma (0 = a bilinear split).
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
    batchnorm: Literal["train", "frozen"] = "train"
    heatmap_loss: Literal["focal", "softmax"] = "focal"
    pose_features: Literal["shared", "own"] = "shared"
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
        if self.batchnorm not in ("train", "frozen"):
            raise ConfigError(
                f"train config {self.name!r}: batchnorm must be 'train' or 'frozen', got {self.batchnorm!r}"
            )
        if self.heatmap_loss not in ("focal", "softmax"):
            raise ConfigError(
                f"train config {self.name!r}: heatmap_loss must be 'focal' or 'softmax', got {self.heatmap_loss!r}"
            )
        if self.pose_features not in ("shared", "own"):
            raise ConfigError(
                f"train config {self.name!r}: pose_features must be 'shared' or 'own', got {self.pose_features!r}"
            )
        if self.target_sigma_px < 0:
            raise ConfigError(f"train config {self.name!r}: target_sigma_px must be >= 0, got {self.target_sigma_px!r}")
        if self.patience is not None and (isinstance(self.patience, bool) or self.patience < 1):
            raise ConfigError(f"train config {self.name!r}: patience must be >= 1, got {self.patience!r}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"train config {self.name!r}: threads must be >= 1, got {self.threads!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def decode(self) -> str:
        """How a decoder trained by this recipe is read (:data:`model.approach.DECODES`)."""
        return MEDIAN if self.heatmap_loss == "softmax" else PEAK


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
            batch_size=64 if stage == 1 else 32,
            schedule="cosine",
            focal=FocalLossConfig(0.75, 2.0, scale),
            augment_flips=True,
            negatives_per_positive=4.0 if stage == 1 else None,
            heatmap_loss="softmax" if stage == 2 else "focal",
            pose_features="own" if stage == 2 else "shared",
            target_sigma_px=1.0 if stage == 2 else 0.0,
            patience=4 if stage == 1 else 5,
        )
    else:
        raise ConfigError(f"unknown training configuration {name!r}; choose 'paper' or 'default'")
    try:
        return replace(base, **overrides)
    except TypeError as error:
        raise ConfigError(f"training configuration override: {error}") from None
