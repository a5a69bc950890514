"""One epoch loop for one process and for a DDP rank: both ways in call :func:`model.loop.run_epochs`
(and :func:`model.loop.split_for_training`), and a one-rank DDP group (gloo on the CPU, in this
process) trains bit for bit the weights one process trains."""

from __future__ import annotations

import socket

import pytest
import torch
import torch.distributed as dist

import model.distributed
import model.loop
import model.train
from model.distributed import train_stage1_ddp
from model.net import NetConfig, build_net
from model.train import train_stage
from model.train_config import named_config
from tests.model.synthetic_crops import synthetic_crops

NET = NetConfig(crop_size=16, widths=(4, 8, 8, 16), dense=(32, 16))


@pytest.fixture
def one_rank_group():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    dist.init_process_group(backend="gloo", init_method=f"tcp://127.0.0.1:{port}", rank=0, world_size=1)
    try:
        yield
    finally:
        dist.destroy_process_group()


def _spy(monkeypatch, calls: list[str]) -> None:
    """Wrap the shared loop where each way in looks it up, recording who called it."""
    real_run, real_split = model.loop.run_epochs, model.loop.split_for_training
    for module in (model.train, model.distributed):
        assert module.run_epochs is real_run and module.split_for_training is real_split

        def run(*args, _who=module.__name__, **kwargs):
            calls.append(f"{_who}.run_epochs")
            return real_run(*args, **kwargs)

        def split(*args, _who=module.__name__, **kwargs):
            calls.append(f"{_who}.split_for_training")
            return real_split(*args, **kwargs)

        monkeypatch.setattr(module, "run_epochs", run)
        monkeypatch.setattr(module, "split_for_training", split)


def test_one_process_and_a_ddp_rank_run_the_same_loop_and_train_the_same_weights(monkeypatch, one_rank_group):
    calls: list[str] = []
    _spy(monkeypatch, calls)
    data = synthetic_crops(n=96, size=16)
    config = named_config("default", 1, threads=1, epochs=2, batch_size=16, negatives_per_positive=0.5, patience=1)
    one, rank = build_net(NET, seed=0), build_net(NET, seed=0)
    alone = train_stage(one, data, config, device=torch.device("cpu"), progress=False)
    ranked = train_stage1_ddp(rank, data, config, device=torch.device("cpu"))
    assert calls == [
        "model.train.split_for_training",
        "model.train.run_epochs",
        "model.distributed.split_for_training",
        "model.distributed.run_epochs",
    ]
    assert ranked.split == {**alone.split, "processes": 1}
    assert ranked.history == alone.history and ranked.metrics == alone.metrics
    assert (ranked.epochs_done, ranked.finished, ranked.stopped_early) == (
        alone.epochs_done,
        alone.finished,
        alone.stopped_early,
    )
    a, b = one.state_dict(), rank.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a), "the step and the reduce differ, nothing else"
