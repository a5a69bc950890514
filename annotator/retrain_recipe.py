"""The stage-1 recipe of a retrain: its knobs (:class:`RetrainRecipe`, what ``binpick retrain``
takes as flags) and the :class:`model.train_config.TrainConfig` they make (:func:`retrain_recipe`).

Imports no torch (the recipe module is loaded only when a recipe is made), so the CLI parses its
flags into :class:`RetrainRecipe` before anything heavy is loaded.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

from store.errors import ConfigError

if TYPE_CHECKING:
    from model.train_config import TrainConfig

#: learning rates of a retrain: small steps when fine-tuning keep what the parent knew
FINE_TUNE_LR, SCRATCH_LR = 5e-4, 2e-3


@dataclass(frozen=True)
class RetrainRecipe:
    """What a retrain's recipe changes of the ``default`` stage-1 recipe (the field docs are the
    flags' help). ``lr`` None: :data:`FINE_TUNE_LR`, or :data:`SCRATCH_LR` from scratch."""

    epochs: int = 10
    """Passes over the training split."""
    batch_size: int = 64
    """Crops per step."""
    lr: float | None = None
    """Learning rate (default 5e-4 fine-tuning, 2e-3 from scratch)."""
    negatives_per_positive: float | None = None
    """Each epoch: every feasible crop and a fresh draw of at most this many infeasible ones per
    feasible (probabilities corrected back to the full class balance); default: all crops."""
    val_fraction: float = 0.2
    """Share of scenes held out for validation (whole scenes)."""
    seed: int = 0
    """Seed of the split, shuffling, augmentation and fresh weights."""
    max_minutes: float | None = None
    """Stop training after this many minutes (the best epoch so far is kept)."""
    threads: int | None = None
    """Torch CPU threads (default: every core this process may use)."""

    def train_config(self, scratch: bool = False) -> TrainConfig:
        """The retrain's stage-1 recipe with these knobs (:func:`retrain_recipe`)."""
        return retrain_recipe(scratch, **asdict(self))


def retrain_recipe(scratch: bool = False, **overrides: Any) -> TrainConfig:
    """The stage-1 training recipe of a retrain: :func:`model.train_config.named_config` ``default``
    with :class:`RetrainRecipe`'s knobs: 10 epochs, 20 % of the scenes held out, every labelled
    crop every epoch (operators' labels are far less unbalanced than synthetic ones: no negative
    subsampling) and lr 5e-4 (2e-3 from ``scratch``). A fine-tune keeps the parent's batch-norm
    statistics (``batchnorm`` "frozen"): a few hundred labelled crops picked by the queue (the
    most uncertain first) are no sample of the scenes the model scores, and normalising by them
    sank held-out AP to chance in the active-learning benchmark. ``overrides`` replace any field
    (``lr=None``: that default)."""
    from model.train_config import named_config

    knobs = {**asdict(RetrainRecipe()), **overrides}
    lr = knobs.pop("lr", None) or (SCRATCH_LR if scratch else FINE_TUNE_LR)
    base = replace(named_config("default", 1), name="retrain", lr=lr, batchnorm="train" if scratch else "frozen")
    try:
        return replace(base, **knobs)
    except TypeError as error:
        raise ConfigError(f"retrain: {error}") from None
