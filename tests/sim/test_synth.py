"""Whole synthetic scenes: determinism, files read back by the real readers, the commands."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from sim.bin import STANDARD_BIN
from sim.camera import ENSENSO_N35_150457
from sim.ground_truth import gt_path_for, read_ground_truth
from sim.parts import make_tee
from sim.synth import ViewConfig, make_scene, write_synth_scene
from store.read import find_scenes, read_scene
from tests.sim.conftest import ROOT, SMALL_HEAP


def test_same_seed_gives_the_same_scene(tee_scene):
    again = make_scene(make_tee(), STANDARD_BIN, SMALL_HEAP, ENSENSO_N35_150457, ViewConfig(), seed=11, index=0)
    np.testing.assert_array_equal(again.gt.T_camera_object, tee_scene.gt.T_camera_object)
    np.testing.assert_array_equal(again.scene.points, tee_scene.scene.points)
    np.testing.assert_array_equal(again.scene.valid, tee_scene.scene.valid)
    assert again.scene.source.content_hash == tee_scene.scene.source.content_hash


def test_another_index_gives_another_scene(tee_scene):
    other = make_scene(make_tee(), STANDARD_BIN, SMALL_HEAP, ENSENSO_N35_150457, ViewConfig(), seed=11, index=1)
    assert not np.allclose(other.gt.T_camera_object[:, :3, 3].mean(0), tee_scene.gt.T_camera_object[:, :3, 3].mean(0))


def test_written_scene_reads_back_with_the_real_readers(tee_scene, tmp_path):
    path = tmp_path / "tee-00000.tif"
    written = write_synth_scene(path, tee_scene)
    scene = read_scene(path)
    assert scene.source.format == "pointmap-tiff"
    np.testing.assert_array_equal(scene.valid, tee_scene.scene.valid)
    np.testing.assert_array_equal(scene.depth, tee_scene.scene.depth)
    assert scene.camera == tee_scene.scene.camera
    np.testing.assert_allclose(scene.T_world_camera, tee_scene.scene.T_world_camera)
    assert find_scenes(tmp_path) == [path], "ground truth and the part mesh are not scenes"
    gt = read_ground_truth(path)
    assert gt_path_for(path).name == "tee-00000.gt.json" and written["ground_truth"].endswith(".gt.json")
    np.testing.assert_array_equal(gt.T_camera_object, tee_scene.gt.T_camera_object)
    assert gt.camera == tee_scene.gt.camera and gt.bin == tee_scene.gt.bin
    np.testing.assert_array_equal(gt.mesh.faces, tee_scene.gt.mesh.faces)
    np.testing.assert_allclose(gt.mesh.vertices, tee_scene.gt.mesh.vertices, atol=1e-7)
    data = json.loads(gt_path_for(path).read_text())
    assert data["scene"] == "tee-00000.tif" and len(data["instances"]) == gt.count


@pytest.mark.slow
def test_synth_then_dataset_commands_make_crops_the_trainer_reads(tmp_path, capsys):
    from cli import dataset, synth
    from model.data import load_stage, read_meta

    scenes, data = tmp_path / "scenes", tmp_path / "data"
    assert synth.main(["--out", str(scenes), "--part", "channel", "--scenes", "1", "--seed", "2",
                       "--count-min", "10", "--count-max", "10", "--quiet"]) == 0  # fmt: skip
    assert sorted(p.name for p in scenes.iterdir()) == [
        "channel-00000.gt.json", "channel-00000.tif", "channel-00000_calib.json", "channel-00000_left.png",
        "channel.gt.ply",
    ]  # fmt: skip
    assert dataset.main(["--scenes", str(scenes), "--out", str(data), "--quiet", "--json", "--previews", "1"]) == 0
    counts = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    meta = read_meta(data)
    preview = cv2.imread(str(data / "previews" / "channel-00000.png"))
    assert preview.shape == (1024, 1280, 3) and (preview[..., 1] > preview[..., 2] + 100).any(), "green = feasible"
    assert meta.parts == ["channel"] and meta.crop["size_px"] == 64
    assert meta.approach is not None and meta.approach["representation"] == "crop-orthographic"
    stage1, stage2 = load_stage(data, 1), load_stage(data, 2)
    assert len(stage1) == counts["stage1"] > 0 and set(np.unique(stage1.label)) <= {0, 1}
    assert len(stage2) == counts["stage2"] > 0
    assert stage2.target_uv.min() >= 0 and stage2.target_uv.max() < 64
    with np.load(data / "stage2" / "shard-00000.npz") as shard:
        from_sampler = shard["source"] == "sampler"
        assert set(shard["source"].tolist()) <= {"sampler", "ground-truth"}
        assert from_sampler.sum() <= stage1.label.sum(), "stage 2 holds only feasible sampler candidates"
        np.testing.assert_allclose(np.linalg.norm(shard["approach_v"], axis=1), 0.10, rtol=1e-5)
        uv = shard["target_uv"]
        assert uv.dtype == np.float32 and (uv != np.rint(uv)).any(), "sub-pixel stage-2 targets, not rounded"


def test_dataset_refuses_a_used_folder_and_leaves_nothing_on_a_bad_scene(tmp_path, gripper):
    from model.crops import CropConfig
    from model.sampling import SamplerConfig
    from sim.dataset import DatasetConfig, build_dataset
    from sim.labels import LabelConfig
    from store.errors import BinpickError

    config = DatasetConfig(CropConfig(size_px=32, extent=0.12), gripper, SamplerConfig(), LabelConfig())
    used = tmp_path / "used"
    used.mkdir()
    (used / "meta.json").write_text("{}")
    with pytest.raises(BinpickError, match="not empty"):
        build_dataset([], used, config, progress=False)
    broken = tmp_path / "broken.tif"
    broken.write_bytes(b"not a tiff")
    with pytest.raises(BinpickError, match=r"broken\.tif"):
        build_dataset([broken], tmp_path / "new", config, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.tif", "used"]


def test_dataset_resume_goes_on_after_a_failure_and_matches_a_build_in_one_go(tmp_path, gripper, monkeypatch):
    import sim.dataset as dataset_module
    from model.crops import CropConfig
    from model.data import load_stage
    from model.sampling import SamplerConfig
    from sim.dataset import DatasetConfig, GroundTruthCandidates, build_dataset, find_synthetic_scenes, partial_folder
    from sim.labels import LabelConfig
    from store.errors import BinpickError

    config = DatasetConfig(CropConfig.version2(32, 0.12), gripper, SamplerConfig(max_candidates=150), LabelConfig(),
                           GroundTruthCandidates(gt_candidates=20))  # fmt: skip
    scenes = [
        p for p in find_synthetic_scenes(ROOT / "sample_scenes") if p.stem.split("-")[0] in ("tee", "flange", "bracket")
    ]
    assert len(scenes) == 3
    monkeypatch.setattr(dataset_module, "CHECKPOINT_SCENES", 1)
    broken = tmp_path / "broken.tif"
    broken.write_bytes(b"not a tiff")
    out = tmp_path / "resumed"
    with pytest.raises(BinpickError, match=r"broken\.tif"):
        build_dataset([*scenes[:2], broken], out, config, progress=False, resume=True)
    assert not out.exists() and (partial_folder(out) / "progress.json").is_file(), "two scenes kept, not the third"
    labelled: list = []
    real_label = dataset_module.label_scene
    monkeypatch.setattr(dataset_module, "label_scene", lambda p, *a: labelled.append(p) or real_label(p, *a))
    meta = build_dataset(scenes, out, config, progress=False, resume=True)
    assert labelled == scenes[2:], "the scenes already written are not labelled again"
    assert not partial_folder(out).exists() and not (out / "progress.json").exists()
    whole = build_dataset(scenes, tmp_path / "whole", config, progress=False)
    assert meta["counts"]["stage1"] == whole["counts"]["stage1"] and meta["counts"]["scenes"] == 3
    for stage in (1, 2):
        a, b = load_stage(out, stage), load_stage(tmp_path / "whole", stage)
        np.testing.assert_array_equal(a.crops, b.crops)
        np.testing.assert_array_equal(a.scene, b.scene)
    other = DatasetConfig(CropConfig.version2(48, 0.12), gripper, SamplerConfig(max_candidates=150), LabelConfig())
    with pytest.raises(BinpickError, match=r"broken\.tif"):
        build_dataset([*scenes[:2], broken], tmp_path / "again", config, progress=False, resume=True)
    with pytest.raises(BinpickError, match="another configuration"):
        build_dataset(scenes, tmp_path / "again", other, progress=False, resume=True)


def test_synth_resume_makes_only_the_missing_scenes(tmp_path):
    from cli import synth

    args = ["--out", str(tmp_path), "--part", "tee", "--scenes", "2", "--seed", "3", "--count-min", "6",
            "--count-max", "6", "--quiet", "--resume", "--json"]  # fmt: skip
    assert synth.main([*args[:5], "1", *args[6:]]) == 0  # the first scene only
    first = (tmp_path / "tee-00000.tif").stat().st_mtime_ns
    jobs = synth.pending_jobs(synth.build_jobs(synth.tyro.cli(synth.SynthArgs, args=args)))
    assert [job.path.name for job in jobs] == ["tee-00001.tif"]
    assert synth.main(args) == 0
    assert (tmp_path / "tee-00000.tif").stat().st_mtime_ns == first and (tmp_path / "tee-00001.gt.json").is_file()
