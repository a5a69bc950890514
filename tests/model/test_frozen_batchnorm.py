"""A fine-tune with frozen batch norm keeps the starting network's statistics (the retrain from a
parent does, so a few hundred queue-picked crops do not renormalise the model) while its weights
learn; the default recipe recalibrates them."""

from __future__ import annotations

import pytest
import torch

from annotator.retrain import retrain_recipe
from model.net import NetConfig, build_net
from model.train import train_stage
from model.train_config import named_config
from store.errors import ConfigError
from tests.model.synthetic_crops import synthetic_crops

CONFIG = NetConfig(crop_size=16, widths=(4, 8, 8, 16))


def _statistics(net) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in net.extractor.state_dict().items() if "running" in k}


def _weights(net) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in net.extractor.state_dict().items() if k.endswith("conv1.weight")}


@pytest.mark.parametrize("batchnorm", ["frozen", "train"])
def test_frozen_batchnorm_keeps_the_statistics_and_trains_the_weights(batchnorm):
    data = synthetic_crops(n=96, size=16)
    net = build_net(CONFIG, seed=0)
    train_stage(net, data, named_config("default", 1, epochs=1, threads=1), progress=False)
    stats, weights = _statistics(net), _weights(net)
    train_stage(net, data, named_config("default", 1, epochs=1, threads=1, batchnorm=batchnorm, seed=3), progress=False)
    same_stats = all(torch.equal(v, net.extractor.state_dict()[k]) for k, v in stats.items())
    assert same_stats == (batchnorm == "frozen")
    assert any(not torch.equal(v, net.extractor.state_dict()[k]) for k, v in weights.items())


def test_the_retrain_freezes_batchnorm_only_when_fine_tuning():
    assert retrain_recipe().batchnorm == "frozen"
    assert retrain_recipe(scratch=True).batchnorm == "train"
    with pytest.raises(ConfigError, match="batchnorm must be 'train' or 'frozen'"):
        named_config("default", 1, batchnorm="sometimes")
