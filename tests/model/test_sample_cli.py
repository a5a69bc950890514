"""``binpick sample``: JSON, preview, saved candidates, overrides and one-line errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from cli.main import main as binpick
from store.write import write_depth_png
from tests.model.synthetic import boxes_scene


@pytest.fixture
def scene_file(tmp_path):
    scene = boxes_scene([(200, 150, 230, 300, 0.03), (300, 150, 330, 300, 0.03)], holes=[(400, 100, 440, 140)])
    write_depth_png(tmp_path / "boxes.png", scene, depth_scale_m=0.0001)
    return tmp_path / "boxes.png"


def _json(capsys, *argv) -> dict:
    assert binpick(["sample", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_reports_candidates_and_time(scene_file, capsys):
    out = _json(capsys, scene_file)
    assert {"path", "candidates", "seconds", "timings_ms", "on_valid_depth", "gripper", "sampler", "best"} <= set(out)
    assert out["path"].endswith("boxes.png") and out["candidates"] >= 10 and out["seconds"] > 0
    assert out["on_valid_depth"] == {"centers": 1.0, "contacts": 1.0}
    assert len(out["best"]) == 10 and len(out["best"][0]["id"]) == 16
    assert out["gripper"]["name"] == "parallel-jaw-60"


def test_text_output_is_one_line(scene_file, capsys):
    assert binpick(["sample", str(scene_file)]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(str(scene_file)) and "candidates in" in line and "\n" not in line


def test_overrides_and_sampler_flags(scene_file, capsys):
    assert _json(capsys, scene_file, "--opening-max-m", "0.02")["candidates"] == 0  # the boxes are 27 mm wide
    assert _json(capsys, scene_file, "--max-candidates", "3")["candidates"] == 3
    out = _json(capsys, scene_file, "--roi-polygon", "280,100 400,100 400,400 280,400")
    assert out["candidates"] > 0 and all(b["center_uv"][0] > 280 for b in out["best"])
    same = _json(capsys, scene_file, "--seed", "0")
    assert [b["id"] for b in same["best"]] == [b["id"] for b in _json(capsys, scene_file)["best"]]


def test_preview_draws_edges_and_candidates(scene_file, tmp_path, capsys):
    out = tmp_path / "preview.png"
    assert binpick(["sample", str(scene_file), "--preview", str(out)]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (480, 640, 3)
    blue = (image[..., 0] > 150) & (image[..., 2] < 100)
    assert blue[150:300, 200:230].sum() > 100 and blue[:, :150].sum() == 0
    black = image.sum(axis=2) == 0
    assert black[150:300, 195:235].sum() > 100  # the box outline


def test_save_writes_the_candidates(scene_file, tmp_path, capsys):
    path = tmp_path / "c.npz"
    out = _json(capsys, scene_file, "--save", path)
    data = np.load(path)
    assert len(data["ids"]) == out["candidates"] and data["contacts_uv"].shape == (out["candidates"], 2, 2)
    assert json.loads(str(data["sampler_json"]))["gripper"]["mu"] == 0.5


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--mu", "-1"], "mu"),
        (["--edge-low-m", "0.01"], "edge_low_m"),
        (["--roi-polygon", "1,2 3,4"], "--roi-polygon"),
        (["--roi-polygon", "1,2 3,x 5,6"], "--roi-polygon"),
        (["--roi-box-min", "0", "0", "0"], "--roi-box-max"),
        (["--gripper", "/nonexistent/g.toml"], "g.toml"),
        (["--preview", "/nonexistent/dir/p.png"], "--preview"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(scene_file, flags, message, capsys):
    assert binpick(["sample", str(scene_file), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_missing_scene_is_one_line(tmp_path, capsys):
    assert binpick(["sample", str(tmp_path / "nothing.tiff")]) == 2
    err = capsys.readouterr().err.strip()
    assert "nothing.tiff" in err and "\n" not in err


def test_a_ground_truth_sidecar_gives_the_guards_a_synthetic_heaps_height(scene_file, capsys):
    from store.synthetic import SYNTHETIC_HEAP_HEIGHT_M, ground_truth_path

    def height(*flags):
        return _json(capsys, scene_file, *flags)["guards"]["height_range_m"][1]

    assert height() == 0.06  # a real scene: the gripper's largest opening
    ground_truth_path(scene_file).write_text("{}")
    assert height() == SYNTHETIC_HEAP_HEIGHT_M
    assert height("--guards.max-height-m", "0.05") == 0.05  # the flag wins over the sidecar
