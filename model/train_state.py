"""The resumable per-epoch state of a training stage (``train-stage{N}.pt``): written after every
finished epoch by :func:`model.loop.run_epochs`, read back by :func:`model.train.train_stage`
with ``resume``.

Tensors, numbers and strings only, so ``torch.load(weights_only=True)`` reads it back: the
network and optimiser state, the epochs done, the history as a float64 table (``history_keys``
name its columns; a missing value is NaN), the best validation score and that epoch's weights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from model.net import GraspNet
from model.train_config import TrainConfig
from store.errors import ConfigError
from store.write import atomic_file


@dataclass
class ResumePoint:
    """Where the epochs start: the first epoch to train (0-based), the history of those before,
    the best validation score so far and that epoch's weights (None: none yet)."""

    epoch: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    best_score: float = -math.inf
    best_state: dict[str, torch.Tensor] | None = None


def save_state(
    path: Path,
    net: GraspNet,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    epoch: int,
    history: list[dict[str, Any]],
    best_score: float,
    best_state: dict[str, torch.Tensor] | None,
) -> None:
    """Write the state after ``epoch`` finished epochs (atomically)."""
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


def load_state(path: Path, net: GraspNet, optimizer: torch.optim.Optimizer, config: TrainConfig) -> ResumePoint:
    """Load the saved network and optimiser state into ``net`` / ``optimizer`` and return where to go on.

    Raises :class:`ConfigError` when the state is of another recipe name or stage.
    """
    saved = torch.load(path, map_location="cpu", weights_only=True)
    if saved.get("config_name") != config.name or int(saved.get("stage", 0)) != config.stage:
        raise ConfigError(
            f"{path}: saved state is of config {saved.get('config_name')!r} stage {saved.get('stage')}, "
            f"not {config.name!r} stage {config.stage}"
        )
    net.load_state_dict(saved["model"])
    optimizer.load_state_dict(saved["optimizer"])
    return ResumePoint(
        epoch=int(saved["epoch"]),
        history=_history_from_tensor(saved.get("history_keys"), saved.get("history")),
        best_score=float(saved.get("best_score", -math.inf)),
        best_state=saved.get("best_model"),
    )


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
