"""Bad output paths and bad files: one line naming the file and the problem, exit 2, nothing left behind."""

from __future__ import annotations

import os

import pytest

from cli.main import main as binpick
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.rectangles import read_cornell
from store.errors import ConfigError, SceneFormatError
from tests.conftest import ROOT
from tests.model.synthetic import boxes_scene

GRIPPER_TOML = default_gripper_file()


@pytest.fixture
def scene_file(tmp_path):
    from store.write import write_point_map_tiff

    path = tmp_path / "scene.tif"
    write_point_map_tiff(path, boxes_scene([(200, 150, 230, 300, 0.03)]))
    return path


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.parametrize("flag", ["--preview", "--save"])
def test_an_output_path_that_is_a_folder_is_one_line_and_leaves_nothing(scene_file, tmp_path, flag, capsys):
    folder = tmp_path / "out"
    folder.mkdir()
    before = set(os.listdir(tmp_path))
    assert binpick(["sample", str(scene_file), flag, str(folder)]) == 2
    err = _one_line_error(capsys)
    assert flag in err and "folder" in err
    assert set(os.listdir(tmp_path)) == before and not os.listdir(folder)


def test_a_preview_that_is_not_a_png_is_refused(scene_file, tmp_path, capsys):
    assert binpick(["sample", str(scene_file), "--preview", str(tmp_path / "p.jpg")]) == 2
    assert ".png" in _one_line_error(capsys)
    assert not (tmp_path / "p.jpg").exists()


def test_written_preview_has_an_ordinary_file_mode(scene_file, tmp_path, capsys):
    out = tmp_path / "p.png"
    assert binpick(["sample", str(scene_file), "--preview", str(out)]) == 0
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_bad_value_in_a_gripper_file_names_the_file_and_the_field(tmp_path):
    text = GRIPPER_TOML.read_text().replace("opening_min_m = 0.008", "opening_min_m = 0.2")
    path = tmp_path / "wide.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"wide\.toml.*opening_min_m"):
        Gripper.load(path)
    path.write_text(GRIPPER_TOML.read_text().replace("mu = 0.5", "mu = -0.5"))
    with pytest.raises(ConfigError, match=r"wide\.toml.*mu must be a positive number"):
        Gripper.load(path)


def test_cornell_errors_give_the_file_line_number_with_blank_lines(tmp_path):
    path = tmp_path / "r.txt"
    path.write_text("1 2\n\n3 4\n5 6\n\n7 x\n")
    with pytest.raises(SceneFormatError, match=r"r\.txt:6:"):
        read_cornell(path)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--seed", "-1"], "--seed"),
        (["--units", "furlong"], "--units"),
        (["--scenes", "0"], "--scenes"),
        (["--part", "nonexistent"], "nonexistent"),
    ],
)
def test_synth_bad_flags_are_one_line(tmp_path, flags, message, capsys):
    args = ["synth", "--out", str(tmp_path / "s"), "--quiet"]
    if "--part" not in flags:
        args += ["--part", "tee"]
    assert binpick([*args, *flags]) == 2
    assert message in _one_line_error(capsys)
    assert not (tmp_path / "s").exists()


def test_synth_out_that_is_a_file_or_below_one_is_one_line(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    for out in (afile, afile / "sub"):
        assert binpick(["synth", "--out", str(out), "--part", "tee", "--quiet"]) == 2
        assert "--out" in _one_line_error(capsys)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--gt-candidates", "-1"], "--gt-candidates"),
        (["--previews", "-1"], "--previews"),
        (["--limit", "0"], "--limit"),
    ],
)
def test_dataset_bad_flags_are_one_line(tmp_path, flags, message, capsys):
    out = tmp_path / "ds"
    assert binpick(["dataset", "--scenes", str(ROOT / "sample_scenes"), "--out", str(out), "--quiet", *flags]) == 2
    assert message in _one_line_error(capsys)
    assert not out.exists()


def test_dataset_out_that_is_a_file_is_one_line(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    for out in (afile, afile / "sub"):
        args = ["dataset", "--scenes", str(ROOT / "sample_scenes"), "--out", str(out), "--quiet"]
        assert binpick(args) == 2
        assert "--out" in _one_line_error(capsys)
