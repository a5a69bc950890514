"""Outputs never clobber inputs (:mod:`store.outputs`), one test per way issue 29 found them to,
each through the CLI on copies of ``sample_scenes/`` files: the refusal is exit status 2 and one
line on stderr, and the input is left as it was."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from cli.main import main
from tests.conftest import ROOT

SAMPLES = ROOT / "sample_scenes"


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    """A copy of a sample scene (point map, calibration, left image, ground truth) in tmp_path."""
    for name in ("channel-00000.tif", "channel-00000_calib.json", "channel-00000_left.png", "channel-00000.gt.json"):
        shutil.copy(SAMPLES / name, tmp_path / name)
    return tmp_path / "channel-00000.tif"


@pytest.fixture
def db(tmp_path: Path, capsys) -> Path:
    path = tmp_path / "labels.db"
    assert main(["db", "init", "--db", str(path)]) == 0
    capsys.readouterr()
    return path


def refused(capsys, *argv: object) -> str:
    """Run ``binpick ARGV``; assert exit status 2 and one stderr line; return it."""
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_export_labels_onto_its_own_database_is_refused_and_the_database_kept(db, capsys):
    before = db.read_bytes()
    err = refused(capsys, "db", "export-labels", db, "--db", db)
    assert "is the database" in err and str(db) in err
    assert db.read_bytes() == before


@pytest.mark.parametrize("suffix", ["-wal", "-shm", "-journal"])
def test_export_labels_onto_a_companion_of_the_database_is_refused(db, suffix, capsys):
    target = db.with_name(db.name + suffix)
    err = refused(capsys, "db", "export-labels", target, "--db", db)
    assert f"{suffix} file" in err and not target.exists()


def test_export_labels_never_replaces_another_database(db, tmp_path, capsys):
    other = tmp_path / "other.db"
    assert main(["db", "init", "--db", str(other)]) == 0
    before = other.read_bytes()
    err = refused(capsys, "db", "export-labels", other, "--db", db)
    assert "is a SQLite database" in err and other.read_bytes() == before


def test_sample_save_onto_the_scene_is_refused(scene, capsys):
    before = scene.read_bytes()
    err = refused(capsys, "sample", scene, "--save", scene)
    assert "--save" in err and "is the input" in err
    assert scene.read_bytes() == before


def test_sample_save_onto_a_hard_link_or_a_symlink_of_the_scene_is_refused(scene, tmp_path, capsys):
    hard, soft = tmp_path / "hard.npz", tmp_path / "soft.npz"
    os.link(scene, hard)
    soft.symlink_to(scene)
    before = scene.read_bytes()
    for target in (hard, soft):
        assert "is the input" in refused(capsys, "sample", scene, "--save", target)
    assert scene.read_bytes() == before and soft.is_symlink()


def test_a_preview_onto_a_sidecar_of_the_scene_is_refused(scene, capsys):
    left = scene.with_name("channel-00000_left.png")
    before = left.read_bytes()
    for command in ("sample", "inspect"):
        assert f"the scene {scene}" in refused(capsys, command, scene, "--preview", left)
    assert left.read_bytes() == before


def test_predict_preview_onto_the_scene_is_refused_before_the_model_is_loaded(scene, capsys):
    before = scene.read_bytes()
    err = refused(capsys, "predict", scene, "--preview", scene)
    assert "--preview" in err and "is the input" in err
    assert scene.read_bytes() == before


def test_predict_preview_needs_a_png_name_like_the_other_previews(scene, tmp_path, capsys):
    err = refused(capsys, "predict", scene, "--preview", tmp_path / "p.jpg")
    assert "--preview" in err and "must end in .png" in err and not (tmp_path / "p.jpg").exists()


def test_a_png_output_never_replaces_a_depth_png_scene(scene, tmp_path, capsys):
    import cv2
    import numpy as np

    depth = tmp_path / "depth.png"
    cv2.imwrite(str(depth), np.full((4, 4), 1000, np.uint16))
    before = depth.read_bytes()
    assert "is a scene file" in refused(capsys, "inspect", scene, "--preview", depth)
    assert depth.read_bytes() == before


def test_picks_import_of_a_bad_log_leaves_no_database_and_no_folder(tmp_path, capsys):
    log = tmp_path / "bad.jsonl"
    log.write_text("not json\n")
    db = tmp_path / "new" / "dirs" / "x.db"
    refused(capsys, "picks", "import", log, "--db", db)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.jsonl"]


def test_picks_import_onto_its_own_log_is_refused(tmp_path, capsys):
    log = tmp_path / "picks.jsonl"
    shutil.copy(SAMPLES / "picks.jsonl", log)
    before = log.read_bytes()
    assert "is the input" in refused(capsys, "picks", "import", log, "--db", log)
    assert log.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["picks.jsonl"]


def test_retrain_into_a_folder_in_use_prints_only_its_refusal(db, tmp_path, capsys):
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("mine")
    err = refused(capsys, "retrain", "--db", db, "--out", taken)
    assert "--out" in err and "not empty" in err and (taken / "keep.txt").read_text() == "mine"


def test_retrain_without_labels_prints_only_its_refusal(db, tmp_path, capsys):
    """The "fine-tuning PARENT" progress line is not printed when retrain refuses before training."""
    err = refused(capsys, "retrain", "--db", db, "--out", tmp_path / "new")
    assert "fine-tuning" not in err and not (tmp_path / "new").exists()


def test_synth_never_replaces_a_scene_already_in_its_folder(scene, tmp_path, capsys):
    taken = tmp_path / "tee-00000.tif"
    shutil.copy(scene, taken)
    before = taken.read_bytes()
    err = refused(capsys, "synth", "--out", tmp_path, "--part", "tee", "--quiet")
    assert "--start-index" in err and "--resume" in err and taken.read_bytes() == before
    assert not (tmp_path / "tee-00000.gt.json").exists()


def test_evaluate_sim_rows_onto_the_gripper_file_is_refused(tmp_path, capsys):
    gripper = tmp_path / "g.toml"
    shutil.copy(ROOT / "model" / "grippers" / "default.toml", gripper)
    before = gripper.read_bytes()
    err = refused(capsys, "evaluate-sim", "--gripper", gripper, "--rows", gripper, "--quiet")
    assert "--rows" in err and "is the input" in err and gripper.read_bytes() == before


def test_two_outputs_of_one_command_may_not_name_the_same_file(scene, tmp_path, capsys):
    out = tmp_path / "both.png"
    assert "give two different paths" in refused(capsys, "sample", scene, "--preview", out, "--save", out)
    assert not out.exists()


def test_dataset_of_a_broken_scene_leaves_no_folder_it_made(tmp_path, capsys):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    shutil.copy(SAMPLES / "channel-00000.gt.json", scenes / "channel-00000.gt.json")
    (scenes / "channel-00000.tif").write_bytes(b"not a tiff")
    assert "channel-00000.tif" in refused(
        capsys, "dataset", "--scenes", scenes, "--out", tmp_path / "new/a/ds", "--quiet"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenes"]
