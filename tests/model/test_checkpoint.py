"""Checkpoints: exact round trip, and clear refusals of mismatched or broken ones."""

from __future__ import annotations

import json

import pytest
import torch

from model.checkpoint import Checkpoint, load_checkpoint, read_meta, save_checkpoint
from model.crops import CropConfig
from model.net import NetConfig, build_net
from store.errors import ConfigError, NotFoundError

TINY = NetConfig(crop_size=16, widths=(2, 4, 4, 8), dense=(8, 4))
CROP = CropConfig(size_px=16, extent=0.09)
GRIPPER = {"name": "test-jaw", "opening_max_m": 0.06}


def _saved(tmp_path, **kwargs):
    net = build_net(TINY, seed=5)
    # make batch-norm statistics non-trivial so they are part of the round trip
    net.train()
    with torch.no_grad():
        net(torch.randn(4, 1, 16, 16))
    net.eval()
    ckpt = Checkpoint(
        net=net, crop=CROP.to_dict(), gripper=GRIPPER, stages=[1], metrics={"stage1": {"roc_auc": 0.9}}, **kwargs
    )
    save_checkpoint(ckpt, tmp_path / "ckpt")
    return net, tmp_path / "ckpt"


def test_round_trip_is_exact(tmp_path):
    net, folder = _saved(tmp_path)
    loaded = load_checkpoint(folder)
    a, b = net.state_dict(), loaded.net.state_dict()
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    x = torch.randn(3, 1, 16, 16)
    with torch.no_grad():
        qa, ha = net(x)
        qb, hb = loaded.net(x)
    assert torch.equal(qa, qb) and torch.equal(ha, hb)
    assert loaded.crop == CROP.to_dict()
    assert loaded.metrics == {"stage1": {"roc_auc": 0.9}}
    assert loaded.stages == [1]


def test_json_holds_config_crop_gripper_and_version(tmp_path):
    _, folder = _saved(tmp_path)
    meta = json.loads((folder / "model.json").read_text())
    assert meta["net"]["widths"] == [2, 4, 4, 8]
    assert meta["crop"]["size_px"] == 16
    assert meta["gripper"]["name"] == "test-jaw"
    assert meta["version"] == 1
    assert read_meta(folder / "model.json")["format"] == "binpick-grasp-cnn"


def test_expected_configs_that_match_load(tmp_path):
    _, folder = _saved(tmp_path)
    load_checkpoint(folder, expect_net=TINY, expect_crop=CROP, expect_gripper=GRIPPER)


def test_mismatched_net_config_names_the_field(tmp_path):
    _, folder = _saved(tmp_path)
    other = NetConfig(crop_size=16, widths=(4, 8, 8, 16), dense=(8, 4))
    with pytest.raises(ConfigError, match=r"net\.widths: checkpoint \[2, 4, 4, 8\], expected \[4, 8, 8, 16\]"):
        load_checkpoint(folder, expect_net=other)


def test_mismatched_crop_and_gripper_are_both_named(tmp_path):
    _, folder = _saved(tmp_path)
    with pytest.raises(ConfigError) as error:
        load_checkpoint(
            folder, expect_crop=CropConfig(size_px=16, extent=0.12), expect_gripper={**GRIPPER, "name": "x"}
        )
    message = str(error.value)
    assert "crop.extent" in message and "gripper.name" in message
    assert "\n" not in message


def test_weights_that_do_not_fit_the_json_are_refused(tmp_path):
    _, folder = _saved(tmp_path)
    meta = json.loads((folder / "model.json").read_text())
    meta["net"]["widths"] = [4, 4, 4, 8]
    (folder / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match=r"weights do not fit the network.*wrong shapes"):
        load_checkpoint(folder)


def test_missing_and_corrupt_files_are_clear(tmp_path):
    with pytest.raises(NotFoundError, match="not a checkpoint"):
        load_checkpoint(tmp_path)
    _, folder = _saved(tmp_path)
    (folder / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(ConfigError, match="cannot read weights"):
        load_checkpoint(folder)


def test_wrong_version_is_refused(tmp_path):
    _, folder = _saved(tmp_path)
    meta = json.loads((folder / "model.json").read_text())
    meta["version"] = 99
    (folder / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="version 99"):
        load_checkpoint(folder)


@pytest.mark.parametrize(
    ("section", "field", "value", "problem"),
    [
        ("net", "widths", [8, 16, 32, 10**6], "widths must be 4 integers in 1..1024"),
        ("net", "dense", [10**7, 256], "dense must be 2 integers in 1..8192"),
        ("net", "crop_size", 2**20, "crop_size must be a multiple of 8"),
        ("net", "crop_size", "48", "crop_size must be a multiple of 8"),
        ("net", "crop_size", True, "crop_size must be a multiple of 8"),
        ("net", "widths", 64, "widths must be a list of integers"),
        ("crop", "size_px", "16", "size_px must be an integer"),
        ("crop", "extent", -1, "extent must be a positive number"),
    ],
)
def test_absurd_or_mistyped_sizes_are_refused_naming_the_file_before_any_allocation(
    tmp_path, monkeypatch, section, field, value, problem
):
    _, folder = _saved(tmp_path)
    meta = json.loads((folder / "model.json").read_text())
    meta[section][field] = value
    (folder / "model.json").write_text(json.dumps(meta))
    import model.checkpoint

    def no_network(*_args, **_kwargs):
        raise AssertionError("a network was built before the configuration was checked")

    monkeypatch.setattr(model.checkpoint, "GraspNet", no_network)
    with pytest.raises(ConfigError, match=f"model.json: .*{problem}"):
        load_checkpoint(folder)


def test_the_one_channel_model_v1_reads_as_trained_and_a_channel_mismatch_is_refused(tmp_path):
    from pathlib import Path

    v1 = load_checkpoint(Path(__file__).resolve().parents[2] / "models" / "v1")
    assert v1.crop["encoding"] == "height" and v1.crop["antialias"] is False
    assert v1.net.config.in_channels == 1
    net = build_net(NetConfig(crop_size=16, widths=(2, 4, 4, 8), dense=(8, 4), in_channels=2), seed=1)
    crop = CropConfig.version2(16, 0.09)
    save_checkpoint(Checkpoint(net=net, crop=crop.to_dict(), gripper=GRIPPER, stages=[1]), tmp_path / "two")
    assert load_checkpoint(tmp_path / "two", expect_crop=crop).net.config.in_channels == 2
    save_checkpoint(Checkpoint(net=net, crop=CROP.to_dict(), gripper=GRIPPER, stages=[1]), tmp_path / "bad")
    with pytest.raises(ConfigError, match=r"in_channels is 2 but crop encoding 'height' gives 1"):
        load_checkpoint(tmp_path / "bad")
