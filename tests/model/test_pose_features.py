"""The pose decoder's own extractor: stage 2 copies the quality extractor and trains the copy, the
quality path (and so every candidate's score) stays bit-identical, the checkpoint round-trips,
inference fuses both extractors, and a network without it reads as before."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from model.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from model.crops import CropConfig
from model.net import NetConfig, build_net, fuse_for_inference
from model.train import train_stage
from model.train_config import named_config
from store.errors import ConfigError
from tests.model.synthetic_crops import synthetic_crops

CONFIG = NetConfig(crop_size=16, widths=(4, 8, 8, 16))


def _trained_stage2(pose_features: str):
    data = synthetic_crops(n=96, size=16)
    net = build_net(CONFIG, seed=0)
    train_stage(net, data, named_config("default", 1, epochs=1, threads=1), progress=False)
    x = torch.from_numpy(data.crops[:8].astype(np.float32))
    net.eval()
    with torch.no_grad():
        before = net.quality(x).clone()
    extractor_before = {k: v.clone() for k, v in net.extractor.state_dict().items()}
    config = named_config("default", 2, epochs=1, threads=1, heatmap_loss="softmax", pose_features=pose_features)
    train_stage(net, data, config, progress=False)
    net.eval()
    with torch.no_grad():
        after = net.quality(x)
    return net, before, after, extractor_before, x


def test_own_pose_features_train_a_copy_and_leave_the_scores_alone():
    net, before, after, extractor_before, _ = _trained_stage2("own")
    assert net.config.pose_features == "own" and net.pose_extractor is not None
    assert torch.equal(before, after)
    assert all(torch.equal(v, net.extractor.state_dict()[k]) for k, v in extractor_before.items())
    moved = [not torch.equal(v, net.pose_extractor.state_dict()[k]) for k, v in extractor_before.items()]
    assert any(moved)


def test_shared_pose_features_keep_the_paper_network():
    net, before, after, _, _ = _trained_stage2("shared")
    assert net.pose_extractor is None and net.config.pose_features == "shared"
    assert "pose_features" not in net.config.to_dict() and torch.equal(before, after)


def test_a_checkpoint_with_own_pose_features_round_trips_and_fuses(tmp_path):
    net, _, _, _, x = _trained_stage2("own")
    crop = CropConfig(size_px=16, extent=0.12).to_dict()
    save_checkpoint(Checkpoint(net=net, crop=crop, gripper={"name": "g"}, stages=[1, 2]), tmp_path)
    loaded = load_checkpoint(tmp_path).net
    assert loaded.config.pose_features == "own"
    with torch.no_grad():
        assert torch.allclose(loaded.heatmap(x), net.heatmap(x))
        assert torch.allclose(fuse_for_inference(loaded).heatmap(x), net.heatmap(x), atol=1e-4)
        assert torch.allclose(fuse_for_inference(loaded).quality(x), net.quality(x), atol=1e-4)


def test_unknown_pose_features_are_refused():
    with pytest.raises(ConfigError, match="pose_features must be 'shared' or 'own'"):
        NetConfig(pose_features="both")
    with pytest.raises(ConfigError, match="pose_features must be 'shared' or 'own'"):
        named_config("default", 2, pose_features="both")
