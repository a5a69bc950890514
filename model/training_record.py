"""What ``binpick train`` records about one stage in the checkpoint's JSON (``training.stage1`` /
``training.stage2`` of ``model.json``): the resolved recipe, how far it got, on what, and how.

(A retrain records :class:`annotator.retrain.RetrainRecord` instead.)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from model.loop import StageResult
    from model.train_config import TrainConfig


@dataclass(frozen=True)
class StageRecord:
    """One trained stage, as ``model.json`` keeps it (keys in this order).

    config: the resolved :class:`model.train_config.TrainConfig`; epochs_done / finished /
    stopped_early: from :class:`model.loop.StageResult`; seconds / minutes: training time (rounded
    to 0.1); train_crops / validation_crops: crops on each side of the split by scene; device: the
    torch device (``cpu``, ``cuda:0``); machine: :func:`store.machine.machine_info`; history: one row
    per epoch; command: the command line that trained it; parent: when it went on from weights
    trained in this stage before (``binpick train --stage 1 --init``; stage 2 from a checkpoint
    that has a decoder, whose last layer is started again), that checkpoint's record of the stage
    (its own parent nested inside), else ``None``; total: epochs and minutes along that chain, this
    run included.
    """

    config: dict[str, Any]
    epochs_done: int
    finished: bool
    seconds: float
    minutes: float
    stopped_early: bool
    train_crops: int
    validation_crops: int
    device: str
    machine: dict[str, Any]
    history: list[dict[str, Any]]
    command: str
    parent: dict[str, Any] | None = None
    total: dict[str, float] | None = None

    @classmethod
    def of(
        cls,
        config: TrainConfig,
        result: StageResult,
        device: str,
        machine: dict[str, Any],
        command: str,
        parent: dict[str, Any] | None = None,
    ) -> StageRecord:
        """The record of ``result``, trained with ``config`` on ``device`` / ``machine`` by ``command``,
        starting from the weights whose record is ``parent`` (``None``: fresh weights)."""
        before = _chain_total(parent)
        return cls(
            config=config.to_dict(),
            epochs_done=result.epochs_done,
            finished=result.finished,
            seconds=round(result.seconds, 1),
            minutes=round(result.seconds / 60.0, 1),
            stopped_early=result.stopped_early,
            train_crops=result.split["train"]["crops"],
            validation_crops=result.split["validation"]["crops"],
            device=device,
            machine=machine,
            history=result.history,
            command=command,
            parent=parent,
            total={
                "epochs": int(before["epochs"]) + result.epochs_done,
                "minutes": round(float(before["minutes"]) + result.seconds / 60.0, 1),
            },
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _chain_total(record: dict[str, Any] | None) -> dict[str, float]:
    """Epochs and minutes along a record's chain of parents, itself included (None: none)."""
    if record is None:
        return {"epochs": 0, "minutes": 0.0}
    return record.get("total") or {"epochs": record["epochs_done"], "minutes": record["minutes"]}
