"""The changes one run makes to a named training recipe (:class:`RecipeOverrides`).

Apart from :mod:`model.train_config` so that it imports no torch: ``binpick train`` parses its
flags into it before anything heavy is loaded (``--help`` stays instant).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from model.train_config import TrainConfig


@dataclass(frozen=True)
class RecipeOverrides:
    """Fields of a named recipe (:func:`model.train_config.named_config`) one run changes; ``None`` keeps the recipe's
    value. ``binpick train`` takes them as flags (the field docs are their help)."""

    epochs: int | None = None
    """Override the recipe's number of epochs."""
    batch_size: int | None = None
    """Override the recipe's batch size."""
    lr: float | None = None
    """Override the recipe's learning rate."""
    max_minutes: float | None = None
    """Stop (resumably) after this many minutes of training."""
    patience: int | None = None
    """Early stopping: stop when this many epochs in a row bring no better validation score
    (stage 1 AP, stage 2 mean approach error); the best epoch's weights are kept (default: the recipe's)."""
    seed: int | None = None
    """Seed for weights, shuffling, augmentation and the split by scene (default 0)."""
    val_fraction: float | None = None
    """Share of scenes held out for validation (default 0.15)."""
    threads: int | None = None
    """Torch CPU threads (default: every core this process may use)."""

    def recipe(self, name: str, stage: int) -> TrainConfig:
        """The ``name`` recipe of ``stage`` with these changes (:func:`model.train_config.named_config`)."""
        from model.train_config import named_config

        return named_config(name, stage, **asdict(self))
