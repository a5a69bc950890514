"""``binpick serve`` flags and scene lists (the app itself: test_app.py, tests/browser)."""

from __future__ import annotations

import pytest

from cli.main import main as binpick
from cli.serve import SAMPLE_SCENES, exposure_warning, scene_entries
from store.write import write_point_map_tiff
from tests.annotator.synthetic import box_scene


def test_scene_list_from_files_and_folders(tmp_path):
    for i in range(2):
        write_point_map_tiff(tmp_path / "bins" / f"b{i}.tiff", box_scene(i))
    single = tmp_path / "single.tiff"
    write_point_map_tiff(single, box_scene(5))
    entries = scene_entries([tmp_path / "bins", single])
    assert [e.name for e in entries] == ["b0.tiff", "b1.tiff", "single.tiff"]
    assert entries[2].path == single


def test_no_arguments_means_the_sample_scenes():
    entries = scene_entries([])
    assert entries and all(e.path is not None and SAMPLE_SCENES in e.path.parents for e in entries)


def test_missing_scene_is_one_clear_error(tmp_path, capsys):
    assert binpick(["serve", str(tmp_path / "nope.tiff"), "--db", str(tmp_path / "x.db"), "--no-model"]) == 2
    err = capsys.readouterr().err
    assert "nope.tiff: no such file or folder" in err and "Traceback" not in err
    assert not (tmp_path / "x.db").exists()  # nothing half-made


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--order", "best"], "--order 'best'"),
        (["--port", "70000"], "--port 70000"),
        (["--operator", "a;b"], "operator"),
    ],
)
def test_bad_flags(tmp_path, capsys, flags, message):
    assert binpick(["serve", "--db", str(tmp_path / "x.db"), "--no-model", *flags]) == 2
    assert message in capsys.readouterr().err


def test_binding_beyond_localhost_warns():
    assert exposure_warning("127.0.0.1", 8080) is None
    message = exposure_warning("0.0.0.0", 8080)
    assert message and "anyone who can reach port 8080 can label" in message


def test_an_unreadable_first_scene_is_refused_before_the_database_is_created(tmp_path, capsys):
    broken = tmp_path / "broken.tiff"
    broken.write_bytes(b"II*\x00 not really a tiff")
    db = tmp_path / "var" / "x.db"
    assert binpick(["serve", str(broken), "--db", str(db), "--no-model"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "broken.tiff" in err and "Traceback" not in err
    assert not db.exists() and not db.parent.exists()


def test_serve_samples_behind_the_guards_with_a_region_of_interest(capsys):
    import tyro

    from annotator.factory import make_sampler
    from cli.serve import ServeArgs, _warn
    from model.gripper import Gripper
    from tests.model.synthetic import boxes_scene

    args = tyro.cli(
        ServeArgs,
        args=["--roi-polygon", "90,290 140,290 140,430 90,430", "--guards.min-width-px", "6"],
    )
    assert args.guards.min_width_px == 6 and args.guards.enabled
    gripper = Gripper("test", 0.008, 0.060, 0.012, 0.03, 0.008, 0.09, 0.5, 0.1)
    part, rim = (100, 300, 130, 420, 0.03), (450, 420, 480, 470, 0.10)
    scene = boxes_scene([part, rim, (250, 100, 600, 400, 0.10)])
    everywhere = make_sampler(gripper, guards=args.guards, warn=_warn)(scene)
    inside = make_sampler(gripper, guards=args.guards, roi=args.roi.region(), warn=_warn)(scene)
    assert len(inside) > 0 and len(everywhere) >= len(inside)
    assert (inside.center_uv[:, 0] < 140).all() and (everywhere.center_uv[:, 0] < 140).all()  # not the rim
    assert "guards: depth" in capsys.readouterr().err


def test_a_busy_port_is_an_error_naming_it(tmp_path, capsys):
    import socket

    scene = tmp_path / "b.tiff"
    write_point_map_tiff(scene, box_scene(0))
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        args = ["serve", str(scene), "--db", str(tmp_path / "x.db"), "--no-model", "--port", str(port)]
        assert binpick(args) == 2
    err = capsys.readouterr().err
    assert f"--port {port}: already in use" in err and "Traceback" not in err


def test_every_capture_of_a_multi_capture_archive_is_a_scene(tmp_path):
    import zipfile

    path = tmp_path / "cell.zip"
    with zipfile.ZipFile(path, "w") as archive:  # names are enough to list the captures
        for base in ("0001_a", "0002_b"):
            for part in ("left.png", "right.png", "calib.json"):
                archive.writestr(f"{base}_{part}", b"")
    entries = scene_entries([path])
    assert [(e.name, e.capture) for e in entries] == [("cell.zip [0001_a]", "0001_a"), ("cell.zip [0002_b]", "0002_b")]
    assert [e.capture for e in scene_entries([path], capture="0002_b")] == [None]  # --capture: that one only


def test_serve_draws_the_viewers_display_budget_of_points_by_default():
    from cli.serve import ServeArgs
    from viewer.scene_view import DEFAULT_MAX_POINTS

    assert ServeArgs().app.max_points == DEFAULT_MAX_POINTS


def test_serve_parses_the_app_config_itself_with_the_same_flags():
    """--operator, --order, --target, --max-points and --models-dir are AppConfig's own fields (no
    copy in ServeArgs); the fields the command fills in from its own flags have none."""
    import dataclasses
    from pathlib import Path

    import tyro

    from cli.serve import ServeArgs
    from viewer.config import AppConfig

    argv = ["--operator", "ana", "--order", "scene", "--target", "5", "--max-points", "7", "--models-dir", "m"]
    args = tyro.cli(ServeArgs, args=argv)
    assert args.app == AppConfig(operator="ana", order="scene", target=5, max_points=7, models_dir=Path("m"))
    assert tyro.cli(ServeArgs, args=[]).app == AppConfig()
    flagged = {"operator", "order", "target", "max_points", "models_dir"}
    assert not flagged & {f.name for f in dataclasses.fields(ServeArgs)}  # not repeated
    for flag in ("--picks-first", "--write-patience", "--hotkeys.feasible", "--feasible"):
        with pytest.raises(SystemExit):
            tyro.cli(ServeArgs, args=[flag, "1"])
