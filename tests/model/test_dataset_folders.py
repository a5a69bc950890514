"""Several dataset folders trained on together: their crops concatenated, folders made with another
configuration or holding the same scene refused with one line naming them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from model.crops import CropConfig
from model.data import CropSet, DatasetError, load_stages, read_metas
from tests.model.synthetic_crops import synthetic_crops, write_dataset

GRIPPER = {"name": "test-jaw", "opening_max_m": 0.06, "approach_length_m": 0.1}
CROP = CropConfig(size_px=16, extent=0.12).to_dict()


def _renamed(data: CropSet, prefix: str) -> CropSet:
    scene = np.array([f"{prefix}-{s}" for s in data.scene])
    return CropSet(data.crops, scene, data.part, data.label, data.target_uv)


def test_two_folders_are_concatenated_in_order(tmp_path):
    a, b = synthetic_crops(n=40, size=16, seed=1), synthetic_crops(n=24, size=16, seed=2)
    write_dataset(tmp_path / "a", _renamed(a, "a"), CROP, GRIPPER)
    write_dataset(tmp_path / "b", _renamed(b, "b"), CROP, GRIPPER)
    folders = (tmp_path / "a", tmp_path / "b")
    meta = read_metas(folders)
    assert meta.crop == CROP and meta.seed == [0, 0]
    for stage in (1, 2):
        both = load_stages(folders, stage)
        assert len(both) == 64 and both.scene[0].startswith("a-") and both.scene[-1].startswith("b-")
        assert np.array_equal(both.crops[40:], b.crops)
    assert np.array_equal(load_stages(folders, 1).label, np.concatenate([a.label, b.label]))
    assert np.allclose(load_stages(folders, 2).target_uv, np.concatenate([a.target_uv, b.target_uv]))


def test_a_folder_made_with_another_crop_is_refused(tmp_path):
    data = synthetic_crops(n=24, size=16)
    write_dataset(tmp_path / "a", _renamed(data, "a"), CROP, GRIPPER)
    write_dataset(tmp_path / "b", _renamed(data, "b"), {**CROP, "extent": 0.09}, GRIPPER)
    with pytest.raises(DatasetError, match=r"b: meta.json 'crop' differs from .*a's"):
        read_metas((tmp_path / "a", tmp_path / "b"))


def test_the_same_scene_in_two_folders_is_refused(tmp_path):
    data = synthetic_crops(n=24, size=16)
    write_dataset(tmp_path / "a", data, CROP, GRIPPER)
    write_dataset(tmp_path / "b", data, CROP, GRIPPER)
    with pytest.raises(DatasetError, match=r"b: scene scene-000 is also in .*a"):
        load_stages((tmp_path / "a", tmp_path / "b"), 1)


def test_binpick_train_takes_several_folders(tmp_path):
    from cli import train
    from model.checkpoint import load_checkpoint

    write_dataset(tmp_path / "a", _renamed(synthetic_crops(n=48, size=16, seed=1), "a"), CROP, GRIPPER)
    write_dataset(tmp_path / "b", _renamed(synthetic_crops(n=48, size=16, seed=2), "b"), CROP, GRIPPER)
    out = tmp_path / "m"
    args = ["--stage", "1", "--data", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out), "--quiet"]
    assert train.main([*args, "--epochs", "1", "--threads", "1", "--widths", "4", "8", "8", "16"]) == 0
    record = load_checkpoint(out).training["stage1"]
    assert record["train_crops"] + record["validation_crops"] == 96
    assert json.loads((out / "model.json").read_text())["data"]["stage1"]["folder"].count(str(tmp_path)) == 2
