"""The two training stages of the grasp CNN.

Stage 1 trains the feature extractor and the quality head on feasible / infeasible crops with the
focal loss. Stage 2 freezes the extractor (weights and batch-norm statistics) and trains the pose
decoder on one-positive-pixel maps with the focal loss scaled by 1000, its last bias starting at
the prior 1 / S² (:meth:`model.net.PoseDecoder.init_prior`).

The recipe of a stage is a :class:`model.train_config.TrainConfig` (``paper`` and ``default``:
:func:`model.train_config.named_config`). This module sets a stage up (what trains, the
optimiser, a resumed state) and runs the epoch loop it shares with the DDP ranks
(:func:`model.loop.run_epochs`, one process's :class:`model.loop.Steps`); the per-epoch pieces
are in :mod:`model.epochs`, the validation in :mod:`model.validation`, the device and threads in
:mod:`model.device`.

Validation is split by scene (:func:`model.data.split_by_scene`). Each epoch writes a resumable
state (``train-stage{N}.pt``, :mod:`model.train_state`: tensors only, read back with
``weights_only=True``); the weights of the best validation epoch are kept. Seeds fix
initialisation, shuffling and augmentation.
"""

from __future__ import annotations

import os

# Before torch starts its OpenMP pool: threads that sleep instead of spinning when they wait. On a
# small shared CPU the spinning default made convolutions 2-4x slower under load (measured).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from collections.abc import Callable
from pathlib import Path

import torch

from model.data import CropSet
from model.device import pick_device, set_threads
from model.epochs import make_optimizer, trainable_parameters
from model.loop import StageResult, Steps, run_epochs, split_for_training
from model.net import GraspNet
from model.train_config import TrainConfig
from model.train_state import ResumePoint, load_state
from store.errors import ConfigError

__all__ = ["StageResult", "train_stage"]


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
    split = split_for_training(data, config)
    if stage == 2 and config.pose_features == "own":
        net.own_pose_features()  # before a resumed state is loaded: it holds the pose extractor's weights
    params = trainable_parameters(net, stage)
    if stage == 2:
        net.pose_decoder.init_prior(net.config.crop_size**2)
    optimizer = make_optimizer(config, params)
    start = ResumePoint()
    if resume and state_path is not None and state_path.exists():
        start = load_state(state_path, net, optimizer, config)
    return run_epochs(
        net,
        split,
        config,
        optimizer,
        Steps.one_process(net, config, device),
        device,
        start=start,
        state_path=state_path,
        progress=progress,
        metres_per_px=metres_per_px,
        length_m=length_m,
        log=log,
    )
