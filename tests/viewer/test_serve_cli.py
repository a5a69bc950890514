"""``binpick serve`` flags and scene lists (the app itself: test_app.py, tests/browser)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cli.main import main as binpick
from cli.serve import SAMPLE_SCENES, exposure_warning, scene_entries
from store.write import write_point_map_tiff
from tests.annotator.synthetic import box_scene
from tests.viewer.handshake import status_line, upgrade_request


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
    before = _tree(tmp_path)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        args = ["serve", str(scene), "--db", str(tmp_path / "var" / "x.db"), "--no-model", "--port", str(port)]
        assert binpick(args) == 2
    err = capsys.readouterr().err
    assert f"--port {port}: already in use" in err and "Traceback" not in err
    assert err.count("\n") == 1  # the refusal alone: no guard report of the first scene before it
    assert _tree(tmp_path) == before  # no database, no folder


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


ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def busy_port():
    """A port something listens on: a serve that gets past its flag checks stops there (exit 2)."""
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        yield busy.getsockname()[1]


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.mark.parametrize(
    "line",
    [
        '{"scene": "b.tiff"',  # not JSON
        '{"scene": "b.tiff", "outcome": "success"}',  # no grasp
        '{"scene": "b.tiff", "candidate_id": "0123456789abcdef", "outcome": "success"}',  # not a candidate of it
    ],
)
def test_a_refused_pick_log_leaves_no_database_or_folder_and_is_the_only_line(tmp_path, capsys, line):
    write_point_map_tiff(tmp_path / "b.tiff", box_scene(0))
    log = tmp_path / "bad.jsonl"
    log.write_text(line + "\n")
    before = _tree(tmp_path)
    assert binpick(["serve", "--picks", str(log), "--db", str(tmp_path / "new" / "dirs" / "x.db"), "--no-model"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"binpick serve: error: --picks {log}:1: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert _tree(tmp_path) == before


def test_a_fifo_as_pick_log_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "picks.jsonl"
    os.mkfifo(fifo)
    command = [sys.executable, "-m", "cli.main", "serve", "--picks", str(fifo), "--db", str(tmp_path / "x.db")]
    run = subprocess.run([*command, "--no-model"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 2
    assert _tree(tmp_path) == ["picks.jsonl"]  # no database made before the log was looked at
    assert run.stderr.startswith(f"binpick serve: error: --picks {fifo}: ") and run.stderr.count("\n") == 1
    assert "FIFO" in run.stderr


@pytest.mark.parametrize(
    "value",
    [
        "not a url",
        "cell-7:8080",
        "ftp://cell-7",
        "http://cell-7:8080/app",
        "http://cell-7?x=1",
        "http://ana@cell-7",
        "http://cell-7:0",
        "http://cell-7:99999",
        "http://999.0.0.1",
        "http://",
    ],
)
def test_an_allow_origin_that_is_not_an_origin_is_refused_naming_it(tmp_path, capsys, busy_port, value):
    scene = tmp_path / "b.tiff"
    write_point_map_tiff(scene, box_scene(0))
    before = _tree(tmp_path)
    args = ["serve", str(scene), "--db", str(tmp_path / "x.db"), "--no-model", "--port", str(busy_port)]
    assert binpick([*args, "--allow-origin", "http://cell-7:8080", value]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"binpick serve: error: --allow-origin '{value}': ") and err.count("\n") == 1, err
    assert _tree(tmp_path) == before


@pytest.mark.parametrize(("flags", "message"), [(["--target", "0"], "--target 0"), (["--target", "-5"], "--target -5")])
def test_flags_refused_before_the_port_is_tried(tmp_path, capsys, busy_port, flags, message):
    scene = tmp_path / "b.tiff"
    write_point_map_tiff(scene, box_scene(0))
    args = ["serve", str(scene), "--db", str(tmp_path / "x.db"), "--no-model", "--port", str(busy_port)]
    assert binpick([*args, *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"binpick serve: error: {message}: ") and err.count("\n") == 1, err


def test_malformed_handshakes_get_400_and_one_line_each_and_serving_goes_on(tmp_path):
    import threading
    import time

    import viser
    from websockets.sync.client import connect

    from bench.browser import serve_subprocess

    scene = tmp_path / "b.tiff"
    write_point_map_tiff(scene, box_scene(0))
    with serve_subprocess([str(scene), "--db", str(tmp_path / "x.db"), "--no-model"]) as served:
        output = list(served.output)
        stdout = served.process.stdout
        assert stdout is not None
        reader = threading.Thread(target=lambda: output.extend(line.rstrip() for line in stdout), daemon=True)
        reader.start()
        port, own = int(served.url.rsplit(":", 1)[1]), served.url
        bad = b"HTTP/1.1 400 Bad Request"
        assert status_line(port, upgrade_request(port, f"Origin: {own}", f"Origin: {own}")) == bad
        assert status_line(port, upgrade_request(port, "Origin: not a url")) == bad
        assert status_line(port, upgrade_request(port, f"Origin: {own}", f"Host: 127.0.0.1:{port}")) == bad
        twice = "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ=="
        assert status_line(port, upgrade_request(port, f"Origin: {own}", twice)) == bad
        socket.create_connection(("127.0.0.1", port), timeout=30).close()  # a preconnect: nothing to say
        assert status_line(port, b"HELLO\x1b[31m\r\n\r\n") == b""  # not HTTP: closed unanswered
        deadline = time.monotonic() + 60  # its line comes once the server sees the connection closed
        while not any("not valid HTTP" in line for line in output) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert status_line(port, upgrade_request(port, f"Origin: {own}")) == b"HTTP/1.1 101 Switching Protocols"
        subprotocols = [f"viser-v{viser.__version__}"]
        with connect(f"ws://127.0.0.1:{port}", origin=own, subprotocols=subprotocols, open_timeout=30) as ws:
            assert ws.recv(timeout=30)  # still serving: viser sends the scene state
    reader.join(timeout=30)
    refused = [line for line in output if line.startswith("binpick serve: refused ")]
    assert "Traceback" not in "\n".join(output)
    assert len(refused) == 5, refused
    assert "with 2 Origin headers (one expected): answered 400" in refused[0]
    assert "an Origin that is not an origin ('not a url'" in refused[1]
    assert "2 Host headers" in refused[2] and "2 Sec-WebSocket-Key headers" in refused[3]
    assert refused[4].startswith("binpick serve: refused a request that is not valid HTTP (") and "\\x1b" in refused[4]
