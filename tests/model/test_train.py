"""Training: both stages learn a learnable toy task, the split is by scene, resume continues."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from model.data import DatasetError, load_stage, read_meta, split_by_scene
from model.epochs import flip_batch
from model.net import NetConfig, build_net
from model.train import train_stage
from model.train_config import named_config
from store.errors import ConfigError, NotFoundError
from tests.model.synthetic_crops import synthetic_crops, write_dataset

NET = NetConfig(crop_size=16, widths=(4, 8, 8, 16), dense=(32, 16))


def test_split_keeps_every_scene_on_one_side():
    scene = np.array([f"s{i % 20}" for i in range(400)])
    train, val = split_by_scene(scene, 0.25, seed=1)
    assert len(train) + len(val) == 400
    assert not set(scene[train]) & set(scene[val])
    assert 1 <= len(set(scene[val])) < 20


def test_split_of_a_scene_is_stable_when_scenes_are_added():
    few = np.array([f"s{i}" for i in range(10)])
    many = np.array([f"s{i}" for i in range(30)])
    held_few = set(few[split_by_scene(few, 0.3, 0)[1]])
    held_many = set(many[split_by_scene(many, 0.3, 0)[1]])
    assert held_few <= held_many


def test_flips_move_the_target_with_the_crop():
    crops = torch.zeros(64, 1, 8, 8)
    uv = torch.tensor([[1, 2]]).repeat(64, 1)
    crops[:, 0, 2, 1] = 1.0
    out, out_uv = flip_batch(crops, uv, torch.Generator().manual_seed(0))
    assert out_uv is not None
    peaks = out[:, 0].reshape(64, -1).argmax(1)
    assert torch.equal(peaks % 8, out_uv[:, 0]) and torch.equal(peaks // 8, out_uv[:, 1])
    assert len({tuple(t) for t in out_uv.tolist()}) == 4


def test_named_configs():
    paper1, paper2 = named_config("paper", 1), named_config("paper", 2)
    assert (paper1.optimizer, paper1.lr, paper1.epochs, paper1.batch_size) == ("sgd", 1e-3, 30, 2)
    assert (paper2.epochs, paper2.batch_size, paper2.focal.scale) == (40, 1, 1000.0)
    assert paper1.focal.alpha == 0.75 and paper1.focal.gamma == 2.0
    assert named_config("default", 1, threads=1, epochs=3).epochs == 3
    with pytest.raises(ConfigError, match="unknown training configuration 'fast'"):
        named_config("fast", 1)
    with pytest.raises(ConfigError, match="batch_size"):
        named_config("default", 1, threads=1, batch_size=0)


@pytest.mark.slow
def test_both_stages_learn_the_toy_task(tmp_path):
    data = synthetic_crops(n=192, size=16)
    net = build_net(NET, seed=0)
    r1 = train_stage(net, data, named_config("default", 1, threads=1, epochs=3, batch_size=32), progress=False)
    assert r1.metrics["roc_auc"] > 0.95
    assert r1.split["by"] == "scene" and r1.split["validation"]["crops"] > 0
    extractor_before = {k: v.clone() for k, v in net.extractor.state_dict().items()}
    r2 = train_stage(
        net,
        data,
        named_config("default", 2, threads=1, epochs=5, batch_size=16, lr=3e-3),
        progress=False,
        metres_per_px=0.005,
        length_m=0.1,
    )
    assert r2.metrics["peak_error_px_mean"] < 3.0
    assert "angle_error_deg_mean" in r2.metrics
    after = net.extractor.state_dict()
    assert all(torch.equal(extractor_before[k], after[k]) for k in after), "stage 2 must freeze the extractor"


def test_resume_continues_from_the_saved_epoch(tmp_path):
    data = synthetic_crops(n=96, size=16)
    cfg = named_config("default", 1, threads=1, epochs=2, batch_size=32)
    full = build_net(NET, seed=0)
    train_stage(full, data, cfg, state_path=tmp_path / "full.pt", progress=False)

    def interrupt(line: str) -> None:
        raise KeyboardInterrupt(line)

    state = tmp_path / "train-stage1.pt"
    with pytest.raises(KeyboardInterrupt, match="epoch 1"):
        train_stage(build_net(NET, seed=0), data, cfg, state_path=state, progress=False, log=interrupt)
    assert torch.load(state, weights_only=True)["epoch"] == 1
    result = train_stage(build_net(NET, seed=0), data, cfg, state_path=state, resume=True, progress=False)
    assert [row["epoch"] for row in result.history] == [1, 2]
    ref = torch.load(tmp_path / "full.pt", weights_only=True)["model"]
    got = torch.load(state, weights_only=True)["model"]
    assert all(torch.allclose(ref[k].float(), got[k].float(), atol=1e-5) for k in ref)


def test_time_budget_stops_and_says_so():
    result = train_stage(
        build_net(NET, seed=0),
        synthetic_crops(n=64, size=16),
        named_config("default", 1, threads=1, epochs=3, batch_size=16, max_minutes=1e-9),
        progress=False,
    )
    assert not result.finished and result.epochs_done == 1


def test_resume_refuses_another_stage(tmp_path):
    data = synthetic_crops(n=48, size=16)
    state = tmp_path / "s.pt"
    train_stage(
        build_net(NET, seed=0),
        data,
        named_config("default", 1, threads=1, epochs=1, batch_size=32),
        state_path=state,
        progress=False,
    )
    with pytest.raises(ConfigError, match="stage 1"):
        train_stage(
            build_net(NET, seed=0),
            data,
            named_config("default", 2, threads=1, epochs=1),
            state_path=state,
            resume=True,
            progress=False,
        )


def test_crop_size_mismatch_is_refused():
    with pytest.raises(ConfigError, match="crop_size"):
        train_stage(
            build_net(NetConfig(crop_size=24), seed=0),
            synthetic_crops(n=8, size=16),
            named_config("default", 1, threads=1),
            progress=False,
        )


def test_dataset_folder_round_trip(tmp_path):
    data = synthetic_crops(n=30, size=16)
    write_dataset(tmp_path, data, crop={"size_px": 16, "extent": 0.09}, gripper={"name": "g"})
    assert read_meta(tmp_path).crop["size_px"] == 16
    s1, s2 = load_stage(tmp_path, 1), load_stage(tmp_path, 2)
    np.testing.assert_array_equal(s1.label, data.label)
    np.testing.assert_array_equal(s2.target_uv, data.target_uv)
    assert s1.crops.dtype == np.float16 and s1.scene.tolist() == data.scene.tolist()


def test_dataset_errors_name_the_file(tmp_path):
    with pytest.raises(NotFoundError, match=r"no meta\.json"):
        read_meta(tmp_path)
    data = synthetic_crops(n=10, size=16)
    write_dataset(tmp_path, data, crop={"size_px": 16, "extent": 0.09}, gripper={"name": "g"}, shards=1)
    bad = dict(np.load(tmp_path / "stage2" / "shard-00000.npz"))
    bad["target_uv"][0] = [40, 0]
    np.savez(tmp_path / "stage2" / "shard-00000.npz", **bad)
    with pytest.raises(DatasetError, match=r"shard-00000.npz: target_uv outside"):
        load_stage(tmp_path, 2)


def test_negative_subsampling_keeps_every_positive_and_draws_negatives():
    from model.epochs import epoch_order, negative_share

    labels = torch.tensor([1.0] * 10 + [0.0] * 90)
    cfg = named_config("default", 1, threads=1, negatives_per_positive=2.0)
    order = epoch_order(cfg, labels, torch.Generator().manual_seed(0))
    assert len(order) == 30 and len(set(order.tolist())) == 30
    assert set(range(10)) <= set(order.tolist())
    other = epoch_order(cfg, labels, torch.Generator().manual_seed(1))
    assert set(order.tolist()) != set(other.tolist()), "a fresh draw of negatives each epoch"
    assert negative_share(cfg, labels.numpy()) == 20 / 90
    assert negative_share(named_config("paper", 1), labels.numpy()) == 1.0


def test_prior_correction_is_recorded():
    data = synthetic_crops(n=96, size=16)
    cfg = named_config("default", 1, threads=1, epochs=1, batch_size=32, negatives_per_positive=0.5)
    result = train_stage(build_net(NET, seed=0), data, cfg, progress=False)
    assert result.metrics["prior_correction_logit"] < 0


def test_sub_pixel_targets_survive_the_dataset_and_mark_their_nearest_pixel(tmp_path):
    from dataclasses import replace

    from model.loss import one_hot_maps

    uv = np.array([[3.3, 7.7], [0.2, 15.4], [8.5, 9.5], [12.0, 4.0]], np.float32)
    data = replace(synthetic_crops(n=4, size=16), target_uv=uv)
    write_dataset(tmp_path, data, crop={"size_px": 16, "extent": 0.09}, gripper={"name": "g"})
    s2 = load_stage(tmp_path, 2)
    assert s2.target_uv.dtype == np.float32
    np.testing.assert_array_equal(s2.target_uv, data.target_uv)  # no rounding on the way
    maps = one_hot_maps(torch.from_numpy(s2.target_uv), 16).numpy()
    rows, cols = np.nonzero(maps.reshape(4, 16, 16))[1:]
    assert cols.tolist() == [3, 0, 8, 12] and rows.tolist() == [8, 15, 10, 4]  # nearest (half to even), not truncated


def test_early_stopping_stops_on_a_stalled_validation_score_and_keeps_the_best_epoch(tmp_path, monkeypatch):
    import model.loop as loop_module

    scores = iter([0.5, 0.7, 0.6, 0.65, 0.69, 0.9, 0.9])  # best at epoch 2, then 3 epochs without a better one
    monkeypatch.setattr(loop_module, "validation_score", lambda stage, metrics: next(scores))
    data = synthetic_crops(n=64, size=16)
    cfg = named_config("default", 1, threads=1, epochs=7, batch_size=32, patience=3)
    state = tmp_path / "train-stage1.pt"
    lines: list[str] = []
    result = train_stage(build_net(NET, seed=0), data, cfg, state_path=state, progress=False, log=lines.append)
    assert result.epochs_done == 5 and result.stopped_early and result.finished
    assert [row["best"] for row in result.history] == [1.0, 1.0, 0.0, 0.0, 0.0]
    assert any("early stop after epoch 5" in line for line in lines)
    again = train_stage(build_net(NET, seed=0), data, cfg, state_path=state, resume=True, progress=False)
    assert again.epochs_done == 5 and again.stopped_early, "a resumed run that had stopped early trains no more"
    with pytest.raises(ConfigError, match="patience"):
        named_config("default", 1, patience=0)


def test_two_channel_crops_train():
    data = synthetic_crops(n=64, size=16)
    two = type(data)(crops=np.concatenate([data.crops, np.ones_like(data.crops)], axis=1), scene=data.scene,
                     part=data.part, label=data.label)  # fmt: skip
    net = build_net(NetConfig(crop_size=16, widths=(4, 8, 8, 16), dense=(32, 16), in_channels=2), seed=0)
    result = train_stage(net, two, named_config("default", 1, threads=1, epochs=1, batch_size=32), progress=False)
    assert result.epochs_done == 1 and two.channels == 2
    with pytest.raises(ConfigError, match="channel"):
        train_stage(build_net(NET, seed=0), two, named_config("default", 1, threads=1, epochs=1), progress=False)
