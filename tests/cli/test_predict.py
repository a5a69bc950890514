"""``binpick predict`` on the real Ensenso capture and on every sample scene, with the default model."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cli.main import main as binpick
from store.read import find_scenes
from tests.conftest import ENSENSO_ZIP, require_real

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_SCENES = ROOT / "sample_scenes"


def _predict(capsys, *argv: str) -> dict:
    assert binpick(["predict", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _check_grasps(result: dict, k: int) -> None:
    grasps = result["grasps"]
    assert len(grasps) == min(k, result["candidates"]) and len(grasps) == k
    scores = [g["score"] for g in grasps]
    assert scores == sorted(scores, reverse=True)
    for g in grasps:
        a, c = np.array(g["approach"]), np.array(g["closing"])
        T = np.array(g["T_camera_gripper"])
        assert abs(np.linalg.norm(a) - 1.0) < 1e-5, "approach is a unit vector"
        assert abs(a @ c) < 1e-5, "approach is perpendicular to the closing direction"
        np.testing.assert_allclose(T[:3, 2], a, atol=1e-5)
        np.testing.assert_allclose(T[3], [0, 0, 0, 1])
        assert 0 < g["width_m"] <= 0.06 + 1e-6
        assert len(g["candidate"]) == 16


@pytest.mark.slow
@pytest.mark.real_data
def test_predict_on_the_real_ensenso_capture(capsys, tmp_path):
    path = require_real(ENSENSO_ZIP)
    preview = tmp_path / "pred.png"
    result = _predict(capsys, str(path), "--top", "5", "--preview", str(preview))
    _check_grasps(result, 5)
    image = cv2.imread(str(preview))
    assert image.shape == (1024, 1280, 3)
    red = (image[..., 2] > 200) & (image[..., 1] < 50) & (image[..., 0] < 50)
    assert red.sum() > 20, "approach dots are drawn"


@pytest.mark.slow
def test_predict_on_every_sample_scene(capsys):
    scenes = find_scenes(SAMPLE_SCENES)
    assert len(scenes) >= 4, "sample_scenes/ holds one scene per part"
    for path in scenes:
        _check_grasps(_predict(capsys, str(path), "--top", "3"), 3)


@pytest.mark.slow
def test_text_output_lists_k_grasps(capsys):
    path = find_scenes(SAMPLE_SCENES)[0]
    assert binpick(["predict", str(path), "--top", "2"]) == 0
    out = capsys.readouterr().out
    assert "#1 " in out and "#2 " in out and "#3 " not in out


def test_missing_scene_is_one_line_and_exit_2(capsys, tmp_path):
    assert binpick(["predict", str(tmp_path / "nope.tif")]) == 2
    err = capsys.readouterr().err.strip()
    assert "nope.tif" in err and len(err.splitlines()) == 1


def test_bad_top_and_bad_model_are_refused(capsys, tmp_path):
    path = str(find_scenes(SAMPLE_SCENES)[0])  # any readable scene: the flags are refused before any work
    assert binpick(["predict", path, "--top", "0"]) == 2
    assert "--top" in capsys.readouterr().err
    assert binpick(["predict", path, "--model", str(tmp_path)]) == 2
    assert "not a checkpoint" in capsys.readouterr().err


def test_a_scene_with_no_candidates_is_an_empty_result_exit_0(capsys, tmp_path):
    path = str(find_scenes(SAMPLE_SCENES)[0])
    preview = tmp_path / "empty.png"
    region = ["--roi-box-min", "5", "5", "5", "--roi-box-max", "6", "6", "6"]  # no contact can lie there
    assert binpick(["predict", path, "--json", "--preview", str(preview), *region]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["candidates"] == 0 and result["grasps"] == []
    assert "no grasp candidates" in captured.err and "Traceback" not in captured.err
    assert cv2.imread(str(preview)) is not None
    assert binpick(["predict", path, *region]) == 0
    assert "0 candidates" in capsys.readouterr().out


def test_the_collision_check_lists_the_free_grasps_first_each_group_by_score(capsys):
    scene = str(SAMPLE_SCENES / "bracket-00000.tif")
    plain = _predict(capsys, scene, "--top", "40")
    checked = _predict(capsys, scene, "--top", "40", "--collision-check", "--check.max-hits", "0")
    assert plain["collision_check"] is None and "observed_hits" not in plain["grasps"][0]
    assert checked["collision_check"]["max_hits"] == 0
    hits = [g["observed_hits"] for g in checked["grasps"]]
    free = [h == 0 for h in hits]
    assert any(free) and not all(free), "the sample scene has both kinds among its 40 best"
    assert free == sorted(free, reverse=True), "free grasps first"
    for group in (True, False):
        scores = [g["score"] for g, f in zip(checked["grasps"], free, strict=True) if f == group]
        assert scores == sorted(scores, reverse=True)
    assert {g["candidate"] for g in checked["grasps"]} == {g["candidate"] for g in plain["grasps"]}  # the same 40


def test_the_vertical_fallback_comes_straight_down_only_where_the_predicted_approach_alone_is_blocked(capsys):
    scene = str(SAMPLE_SCENES / "tee-00000.tif")
    checked = {g["candidate"]: g for g in _predict(capsys, scene, "--top", "40", "--collision-check")["grasps"]}
    fallback = _predict(capsys, scene, "--top", "40", "--collision-check", "--vertical-fallback")["grasps"]
    down = [g for g in fallback if g["vertical_fallback"]]
    assert down, "the sample scene has a grasp blocked on its predicted approach but free straight down"
    for g in down:
        assert checked[g["candidate"]]["observed_hits"] > 0 and g["observed_hits"] == 0
        np.testing.assert_allclose(g["approach"], [0.0, 0.0, 1.0], atol=1e-6)  # the gripper moves down the view axis
        assert g["tilt_deg"] == 0.0
    for g in fallback:
        if not g["vertical_fallback"]:
            assert g["approach"] == checked[g["candidate"]]["approach"]
    assert binpick(["predict", scene, "--vertical-fallback"]) == 2
    assert "--vertical-fallback needs --collision-check" in capsys.readouterr().err


def test_a_synthetic_heap_gets_the_height_of_its_sidecar_and_a_copy_without_one_the_gripper_opening(capsys, tmp_path):
    import shutil

    from store.synthetic import SYNTHETIC_HEAP_HEIGHT_M

    scene = SAMPLE_SCENES / "tee-00000.tif"
    for name in ("tee-00000.tif", "tee-00000_calib.json", "tee-00000_left.png"):  # no tee-00000.gt.json
        shutil.copy(SAMPLE_SCENES / name, tmp_path / name)
    flags = ["--top", "1", "--no-bin-from-ground-truth"]
    synthetic = _predict(capsys, str(scene), *flags)["guards"]
    real = _predict(capsys, str(tmp_path / "tee-00000.tif"), *flags)["guards"]
    assert synthetic["height_range_m"][1] == SYNTHETIC_HEAP_HEIGHT_M
    assert real["height_range_m"][1] == 0.06  # the model's gripper's largest opening
    assert synthetic["candidates_in"] > real["candidates_in"]  # the heap's top is sampled
