"""Inference: batched scoring, the top-K approach, and the 6-DoF poses it returns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from model.checkpoint import Checkpoint, read_meta, save_checkpoint
from model.crops import CropConfig
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.inference import DEFAULT_MODEL, approach_for, load_model, predict_scene, rank, score_candidates
from model.net import NetConfig, build_net
from model.sampling import SamplerConfig, sample_candidates
from store.errors import NotFoundError
from tests.model.synthetic import boxes_scene

ROOT = Path(__file__).resolve().parents[2]
GRIPPER = Gripper.load(default_gripper_file())
TINY = NetConfig(crop_size=16, widths=(4, 8, 8, 16), dense=(32, 16))


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    net = build_net(TINY, seed=3)
    net.train()
    with torch.no_grad():  # non-trivial batch-norm statistics, so folding them is tested
        net(torch.randn(8, 1, 16, 16))
    # a decoder whose output varies, so peaks are not all at pixel 0
    torch.nn.init.normal_(net.pose_decoder.out.weight, std=0.5)
    net.eval()
    crop = CropConfig(size_px=16, extent=2 * GRIPPER.opening_max_m)
    save_checkpoint(Checkpoint(net=net, crop=crop.to_dict(), gripper=GRIPPER.to_dict(), stages=[1, 2]), folder)
    return load_model(folder, device="cpu")


@pytest.fixture(scope="module")
def scene():
    return boxes_scene([(200, 150, 240, 330, 0.03), (300, 200, 330, 260, 0.02), (400, 120, 436, 300, 0.04)])


def test_fused_scoring_equals_the_plain_network(tiny_model):
    crops = np.random.default_rng(0).uniform(-1, 1, (70, 1, 16, 16)).astype(np.float32)
    with torch.no_grad():
        plain = torch.sigmoid(tiny_model.net.quality(torch.from_numpy(crops))).numpy()
        plain_maps = torch.sigmoid(tiny_model.net.heatmap(torch.from_numpy(crops))).numpy()
    np.testing.assert_allclose(tiny_model.score_crops(crops), plain, atol=1e-5)
    np.testing.assert_allclose(tiny_model.heatmaps(crops), plain_maps, atol=1e-5)


def test_scoring_rejects_crops_of_another_size(tiny_model):
    with pytest.raises(ValueError, match=r"\(N, 1, 16, 16\)"):
        tiny_model.score_crops(np.zeros((2, 1, 32, 32), np.float32))


def test_rank_is_best_first_and_stable():
    assert rank(np.array([0.2, 0.9, 0.5, 0.9]), 3).tolist() == [1, 3, 2]


def test_predict_scene_returns_ranked_6dof_grasps(tiny_model, scene):
    ranked = predict_scene(scene, tiny_model, GRIPPER, SamplerConfig(), top_k=5)
    assert len(ranked.candidates) >= 5 and len(ranked) == 5
    scores = ranked.scores[ranked.index]
    assert np.all(np.diff(scores) <= 0)
    assert scores[0] == ranked.scores.max()
    a = ranked.approach
    np.testing.assert_allclose(np.linalg.norm(a.approach, axis=1), 1.0, atol=1e-9)
    closing = ranked.candidates.closing_m[ranked.index]
    np.testing.assert_allclose(np.sum(a.approach * closing, axis=1), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(a.vector_m, axis=1), GRIPPER.approach_length_m, rtol=1e-9)
    R = a.T_camera_gripper[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(R[:, :, 2], a.approach)
    np.testing.assert_allclose(a.T_camera_gripper[:, :3, 3], ranked.candidates.center_m[ranked.index], atol=1e-6)
    assert np.all(a.approach[:, 2] > 0), "the gripper comes from the camera side"
    rows = ranked.to_json()
    assert [r["rank"] for r in rows] == [1, 2, 3, 4, 5]
    assert len(rows[0]["candidate"]) == 16 and np.shape(rows[0]["T_camera_gripper"]) == (4, 4)


def test_a_dot_at_the_crop_centre_approaches_along_the_viewing_ray(tiny_model, scene, monkeypatch):
    def centre_peak(images):
        maps = np.zeros((len(images), 16, 16), np.float32)
        maps[:, 7:9, 7:9] = 1.0  # centroid at (7.5, 7.5), the crop centre
        return maps

    monkeypatch.setattr(tiny_model, "heatmaps", centre_peak)
    candidates = sample_candidates(scene, GRIPPER, SamplerConfig())
    result = approach_for(tiny_model, scene, candidates, np.arange(4), GRIPPER)
    chosen = candidates.subset(np.arange(4))
    ray = chosen.center_m.astype(np.float64)
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    c = chosen.closing_m
    expected = ray - np.sum(ray * c, axis=1, keepdims=True) * c
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(result.approach, expected, atol=1e-6)
    np.testing.assert_allclose(result.dot_uv, chosen.center_uv, atol=1e-3)


def test_score_candidates_and_approach_for_agree_with_predict_scene(tiny_model, scene):
    candidates = sample_candidates(scene, GRIPPER, SamplerConfig())
    scores, crops = score_candidates(tiny_model, scene, candidates)
    ranked = predict_scene(scene, tiny_model, GRIPPER, top_k=3, candidates=candidates)
    np.testing.assert_array_equal(scores, ranked.scores)
    alone = approach_for(tiny_model, scene, candidates, ranked.index, GRIPPER)
    with_crops = approach_for(tiny_model, scene, candidates, ranked.index, GRIPPER, crops=crops)
    np.testing.assert_allclose(alone.T_camera_gripper, ranked.approach.T_camera_gripper, atol=1e-9)
    np.testing.assert_allclose(with_crops.T_camera_gripper, ranked.approach.T_camera_gripper, atol=1e-9)


def test_approach_for_checks_indices(tiny_model, scene):
    candidates = sample_candidates(scene, GRIPPER, SamplerConfig())
    with pytest.raises(ValueError, match="indices"):
        approach_for(tiny_model, scene, candidates, [len(candidates)], GRIPPER)


def test_load_model_names_the_folder(tmp_path):
    with pytest.raises(NotFoundError, match=str(tmp_path)):
        load_model(tmp_path)


def test_the_default_model_is_committed_with_held_out_metrics():
    meta = read_meta(DEFAULT_MODEL)
    assert meta["stages"] == [1, 2]
    s1, s2 = meta["metrics"]["stage1"], meta["metrics"]["stage2"]
    assert s1["split"]["by"] == "scene" and s1["count"] > 0
    for key in ("average_precision", "roc_auc", "accuracy_at_0_5", "expected_calibration_error"):
        assert 0.0 <= s1[key] <= 1.0
    assert s2["peak_error_px_mean"] >= 0 and s2["angle_error_deg_mean"] >= 0
    size = sum(p.stat().st_size for p in DEFAULT_MODEL.iterdir() if p.is_file())
    assert size <= 20 * 2**20
    model = load_model(DEFAULT_MODEL, device="cpu")
    assert model.gripper is not None
