"""Stage-1 training on several processes with PyTorch DistributedDataParallel (DDP).

The same split by scene, recipe, seed and steps as :func:`model.train.train_stage`: every rank
holds the whole :class:`model.data.CropSet`, draws the same epoch order and flips from the same
seeded generator, and takes its slice of each batch (rank r: rows r, r + world, ...), so the
gradients DDP averages are those of the whole batch. Only batch-norm's batch statistics differ
(each rank normalises its own slice), so scores differ slightly from a one-process run. A batch
is cut to a multiple of the number of processes (at most ``world - 1`` crops of an epoch's last
batch are left out). After each epoch every rank recomputes the batch-norm statistics over the
same crops (identical weights: identical statistics); rank 0 scores the validation scenes,
keeps the best epoch, decides early stopping (``patience``, as ``train_stage``) and is the one
that writes. ``max_minutes`` is checked at the end of each epoch (rank 0 decides, every rank stops).
The loop is the one-process loop's (:func:`model.loop.run_epochs`); :func:`rank_steps` is what
a rank does differently (its slice of a step, the reduce across ranks).

Two ways in:

- :func:`train_stage1_parallel` (``binpick retrain --nproc N``): starts N processes on this
  machine (spawned; gloo on CPU, NCCL when CUDA is present, one GPU per rank), trains, and loads
  rank 0's weights back into the caller's network.
- :func:`train_stage1_ddp` inside a process group that is already running, e.g. started by
  ``torchrun`` on several machines (``WORLD_SIZE`` / ``RANK`` / ``MASTER_ADDR`` in the environment;
  :func:`in_worker` joins the group).
"""

from __future__ import annotations

import os
import socket
import tempfile
import threading
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from model.data import CropSet
from model.device import pick_device, set_threads
from model.epochs import make_optimizer, trainable_parameters
from model.loop import Steps, run_epochs, split_for_training
from model.loss import quality_loss
from model.net import GraspNet, NetConfig, build_net
from model.train import StageResult  # (also sets OMP_WAIT_POLICY before torch's first parallel region)
from model.train_config import TrainConfig
from store.errors import ConfigError


def world_size() -> int:
    """Processes in the running group (1 without one)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def rank() -> int:
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def in_worker() -> bool:
    """True inside a group of several processes (launched by torchrun: ``WORLD_SIZE`` > 1); joins it."""
    if world_size() > 1:
        return True
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return False
    dist.init_process_group(backend="nccl" if torch.cuda.is_available() else "gloo")
    if torch.cuda.is_available():
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    return True


def is_writer() -> bool:
    """Whether this process writes results: rank 0, or the only process."""
    return not in_worker() or rank() == 0


class _Quality(nn.Module):
    """The network's quality path as a module's ``forward``, which is what DDP wraps."""

    def __init__(self, net: GraspNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        return self.net.quality(crops)


def _device_for_rank(device: torch.device | None) -> torch.device:
    if device is not None and device.type != "cuda":
        return device
    if torch.cuda.is_available():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", str(rank() % torch.cuda.device_count()))))
    return torch.device("cpu")


def train_stage1_ddp(
    net: GraspNet,
    data: CropSet,
    config: TrainConfig,
    device: torch.device | None = None,
    log: Callable[[str], None] | None = None,
) -> StageResult:
    """Train ``net`` in place (stage 1) as one rank of the running process group.

    data: every rank's whole crop set, crops (N, 1, S, S) float16 with labels (N,). Returns the
    validation metrics of the kept weights on rank 0 (other ranks: their own last weights and an
    empty ``metrics``). threads: ``config.threads``, else this machine's cores shared by the ranks.
    """
    if config.stage != 1 or data.label is None:
        raise ConfigError("distributed training: stage 1 with labelled crops only")
    if data.crop_size != net.config.crop_size:
        raise ConfigError(f"data crops are {data.crop_size} px, the network's crop_size is {net.config.crop_size}")
    world = world_size()
    dev = _device_for_rank(device)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    local = int(os.environ.get("LOCAL_WORLD_SIZE", world))
    set_threads(config.threads or max(1, cores // local))
    net.to(dev)
    split = split_for_training(data, config)
    params = trainable_parameters(net, 1)
    model = nn.parallel.DistributedDataParallel(
        _Quality(net), device_ids=[dev.index] if dev.type == "cuda" else None, broadcast_buffers=False
    )
    optimizer = make_optimizer(config, params)
    result = run_epochs(net, split, config, optimizer, rank_steps(model, config, dev), dev, log=log)
    return replace(result, split={**result.split, "processes": world})


def rank_steps(model: nn.Module, config: TrainConfig, device: torch.device) -> Steps:
    """This rank's part of the shared loop: rows r, r + world, ... of each batch (cut to a multiple
    of the number of processes) through the DDP-wrapped ``model`` (its backward averages the
    gradients of the ranks' slices), the epoch's loss averaged over every rank's crops, rank 0's
    stop decisions told to every rank, rank 0 scoring."""
    me, world = rank(), world_size()

    def rows(batch: int) -> torch.Tensor | None:
        usable = batch - batch % world
        return torch.arange(me, usable, world) if usable else None

    return Steps(
        loss=lambda crops, targets: quality_loss(model(crops.to(device)), targets.to(device), config.focal),
        rows=rows,
        reduce_loss=lambda total, seen: _mean_over_ranks(total, seen, device),
        agree=lambda flag: _any_rank(flag, device),
        processes=world,
        scores=me == 0,
        budget_each_step=False,
        pose_extractor_in_stage1=False,
    )


def _mean_over_ranks(total: float, seen: int, device: torch.device) -> float:
    """The mean training loss of an epoch over every rank's crops."""
    sums = torch.tensor([total, float(seen)], dtype=torch.float64, device=device)
    dist.all_reduce(sums)
    return float(sums[0] / max(sums[1].item(), 1.0))


def _any_rank(flag: bool, device: torch.device) -> bool:
    """Rank 0's ``flag``, told to every rank (so every rank stops at the same epoch)."""
    value = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.broadcast(value, src=0)
    return bool(value.item() > 0.5)


# --- several processes on this machine ----------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _worker(local_rank: int, nproc: int, port: int, folder: str, config: TrainConfig, device: str, lines: Any) -> None:
    """One spawned rank: join the group, train, and (rank 0) save the weights and the result."""
    cuda = device.startswith("cuda")
    if cuda:
        torch.cuda.set_device(local_rank)
    os.environ["LOCAL_WORLD_SIZE"] = str(nproc)
    dist.init_process_group(
        backend="nccl" if cuda else "gloo", init_method=f"tcp://127.0.0.1:{port}", rank=local_rank, world_size=nproc
    )
    try:
        work = Path(folder)
        saved = torch.load(work / "net.pt", map_location="cpu", weights_only=False)
        net = build_net(NetConfig.from_dict(saved["config"]))
        net.load_state_dict(saved["state"])
        crops = np.load(work / "crops.npy", mmap_mode="r")
        data = CropSet(
            crops=np.asarray(crops), scene=np.load(work / "scene.npy"), part=np.load(work / "part.npy"),
            label=np.load(work / "label.npy"),
        )  # fmt: skip
        log = (lambda line: lines.put(line)) if local_rank == 0 else None
        dev = torch.device("cuda", local_rank) if cuda else torch.device("cpu")
        result = train_stage1_ddp(net, data, config, device=dev, log=log)
        if local_rank == 0:
            state = {k: v.cpu() for k, v in net.state_dict().items()}
            torch.save({"state": state, "result": asdict(result)}, work / "result.pt")
    finally:
        dist.destroy_process_group()


def train_stage1_parallel(
    net: GraspNet,
    data: CropSet,
    config: TrainConfig,
    nproc: int,
    device: torch.device | None = None,
    log: Callable[[str], None] | None = None,
) -> StageResult:
    """Train ``net`` in place (stage 1) with ``nproc`` DDP processes on this machine.

    The crops go to the ranks through a temporary folder (memory-mapped); rank 0's per-epoch lines
    come back to ``log``; its kept weights are loaded into ``net``. CUDA: one GPU per rank (NCCL).
    """
    import torch.multiprocessing as mp

    if nproc < 2:
        raise ConfigError(f"nproc must be >= 2 for distributed training, got {nproc}")
    dev = device if device is not None else pick_device()
    if dev.type == "cuda" and torch.cuda.device_count() < nproc:
        raise ConfigError(f"--nproc {nproc}: only {torch.cuda.device_count()} GPU(s) here")
    ctx = mp.get_context("spawn")
    lines = ctx.SimpleQueue()
    with tempfile.TemporaryDirectory(prefix="binpick-ddp-") as folder:
        work = Path(folder)
        np.save(work / "crops.npy", data.crops)
        np.save(work / "scene.npy", data.scene)
        np.save(work / "part.npy", data.part)
        assert data.label is not None
        np.save(work / "label.npy", data.label)
        torch.save({"config": net.config.to_dict(), "state": net.cpu().state_dict()}, work / "net.pt")
        relay = threading.Thread(target=_relay, args=(lines, log), daemon=True)
        relay.start()
        try:
            args = (nproc, _free_port(), folder, config, dev.type, lines)
            mp.start_processes(_worker, args=args, nprocs=nproc, join=True, start_method="spawn")
        finally:
            lines.put(None)
            relay.join(timeout=10)
        saved = torch.load(work / "result.pt", map_location="cpu", weights_only=False)
    net.load_state_dict(saved["state"])
    net.to(dev)
    return StageResult(**saved["result"])


def _relay(lines: Any, log: Callable[[str], None] | None) -> None:
    """Rank 0's lines to ``log`` until the None that ends them."""
    while (line := lines.get()) is not None:
        if log:
            log(line)
