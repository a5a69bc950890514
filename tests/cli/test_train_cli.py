"""``binpick train``: both stages from a dataset folder, the training record, early stopping, and
a dataset whose crops contradict its meta.json refused."""

from __future__ import annotations

import numpy as np
import pytest

from cli import train
from model.checkpoint import load_checkpoint
from model.crops import CropConfig
from model.data import CropSet
from store.errors import ConfigError
from tests.model.synthetic_crops import synthetic_crops, write_dataset

GRIPPER = {"name": "test-jaw", "opening_max_m": 0.06, "approach_length_m": 0.1}


def _two_channel(data: CropSet) -> CropSet:
    share = np.ones_like(data.crops)
    return CropSet(np.concatenate([data.crops, share], axis=1), data.scene, data.part, data.label, data.target_uv)


def test_both_stages_write_a_checkpoint_with_its_training_record(tmp_path, capsys):
    crop = CropConfig.version2(16, 0.12)
    write_dataset(tmp_path / "data", _two_channel(synthetic_crops(n=96, size=16)), crop.to_dict(), GRIPPER)
    out = tmp_path / "model"
    common = [
        "--data",
        str(tmp_path / "data"),
        "--out",
        str(out),
        "--quiet",
        "--threads",
        "1",
        "--widths",
        "4",
        "8",
        "8",
        "16",
    ]
    assert train.main(["--stage", "1", *common, "--epochs", "2", "--patience", "1"]) == 0
    stage2 = [a for a in common if a not in ("--widths", "4", "8", "16")]
    assert train.main(["--stage", "2", *stage2, "--epochs", "1"]) == 0
    assert '"stage": 2' in capsys.readouterr().out
    checkpoint = load_checkpoint(out, expect_crop=crop)
    assert checkpoint.net.config.in_channels == 2 and checkpoint.stages == [1, 2]
    record = checkpoint.training["stage1"]
    assert record["train_crops"] + record["validation_crops"] == 96 and record["minutes"] >= 0
    assert record["machine"]["cores"] >= 1 and record["device"] == "cpu" and record["config"]["patience"] == 1
    assert 1 <= record["epochs_done"] <= 2 and record["finished"]
    assert record["stopped_early"] == (record["epochs_done"] == 1)
    assert checkpoint.training["stage2"]["epochs_done"] == 1


def test_crops_whose_channels_contradict_meta_json_are_refused(tmp_path):
    write_dataset(tmp_path / "data", synthetic_crops(n=48, size=16), CropConfig.version2(16, 0.12).to_dict(), GRIPPER)
    with pytest.raises(
        ConfigError, match=r"crops have 1 channel\(s\) but meta.json's crop encoding 'height\+validity' has 2"
    ):
        train.main(["--stage", "1", "--data", str(tmp_path / "data"), "--out", str(tmp_path / "m"), "--quiet"])


def _stage1_then_2(tmp_path, config: str):
    crop = CropConfig.version2(16, 0.12)
    write_dataset(tmp_path / "data", _two_channel(synthetic_crops(n=96, size=16)), crop.to_dict(), GRIPPER)
    out = tmp_path / f"model-{config}"
    common = ["--data", str(tmp_path / "data"), "--quiet", "--threads", "1", "--config", config, "--epochs", "1"]
    assert train.main(["--stage", "1", *common, "--out", str(out), "--widths", "4", "8", "8", "16"]) == 0
    assert train.main(["--stage", "2", *common, "--out", str(out), "--batch-size", "16"]) == 0
    return crop, common, out


def _tensors(module) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in module.state_dict().items()}


def test_stage1_fine_tunes_a_checkpoint_and_keeps_a_decoder_with_its_own_extractor(tmp_path):
    crop, common, parent = _stage1_then_2(tmp_path, "default")
    before = load_checkpoint(parent, expect_crop=crop)
    assert before.net.pose_extractor is not None
    out = tmp_path / "fine"
    assert train.main(["--stage", "1", *common, "--out", str(out), "--init", str(parent), "--lr", "0.01"]) == 0
    after = load_checkpoint(out, expect_crop=crop)
    assert after.stages == [1, 2] and after.net.config.widths == before.net.config.widths
    for name in ("pose_extractor", "pose_decoder"):  # the decoder and what it reads: untouched
        old, new = _tensors(getattr(before.net, name)), _tensors(getattr(after.net, name))
        assert all(np.array_equal(old[k], new[k]) for k in old)
    old, new = _tensors(before.net.extractor), _tensors(after.net.extractor)
    assert any(not np.array_equal(old[k], new[k]) for k in old)  # ... while the quality path trained
    assert after.training["stage2"] == before.training["stage2"] and after.approach == before.approach
    assert after.data["stage1"]["init"] == str(parent) and "--init" in after.training["stage1"]["command"]
    record, first = after.training["stage1"], before.training["stage1"]
    assert record["parent"] == first and first["parent"] is None  # the lineage of the quality path
    assert record["total"]["epochs"] == first["epochs_done"] + record["epochs_done"] == 2
    assert train.main(["--stage", "2", *common, "--out", str(out), "--batch-size", "16"]) == 0  # the decoder goes on
    again = load_checkpoint(out, expect_crop=crop).training
    assert again["stage2"]["parent"] == before.training["stage2"] and again["stage2"]["total"]["epochs"] == 2
    assert again["stage1"] == record and before.training["stage2"]["parent"] is None


def test_stage1_fine_tuning_drops_a_decoder_that_reads_the_retrained_extractor(tmp_path):
    crop, common, parent = _stage1_then_2(tmp_path, "paper")
    assert load_checkpoint(parent, expect_crop=crop).net.pose_extractor is None
    out = tmp_path / "fine"
    assert train.main(["--stage", "1", *common, "--out", str(out), "--init", str(parent)]) == 0
    after = load_checkpoint(out, expect_crop=crop)
    assert after.stages == [1] and "stage2" not in after.training and "stage2" not in after.metrics
    with pytest.raises(ConfigError, match="--widths and --init exclude each other"):
        train.main(["--stage", "1", *common, "--out", str(out), "--init", str(parent), "--widths", "4", "8", "8", "16"])


def test_the_recipe_flags_parse_into_the_recipe_overrides():
    import tyro

    from cli.train import TrainArgs
    from model.train_config import named_config
    from model.train_overrides import RecipeOverrides

    argv = ["--stage", "1", "--data", "d", "--out", "o", "--epochs", "3", "--seed", "2", "--quiet"]
    args = tyro.cli(TrainArgs, args=argv)
    assert args.recipe == RecipeOverrides(epochs=3, seed=2) and args.run.quiet
    assert args.recipe.recipe("paper", 2) == named_config("paper", 2, epochs=3, seed=2)
    assert RecipeOverrides().recipe("default", 1) == named_config("default", 1)
