"""``binpick picks import`` refuses what it cannot read within bounds, in one line, writing nothing:
a FIFO, a device or a folder as the log (at once, never blocking), a number a line keeps that is
infinite or beyond 64 bits, a line over the cap."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from annotator.factory import make_reader, make_sampler
from cli.main import main
from cli.serve import DEFAULT_GRIPPER
from model.gripper import Gripper
from store import picklog
from store.candidates import id_to_hex
from store.write import write_point_map_tiff
from tests.annotator.synthetic import box_scene


def tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def refused_in_one_line(args: list[str], folder: Path, capsys) -> str:
    """Runs ``binpick picks import ARGS --db FOLDER/labels.db``; asserts exit 2, one line on
    stderr, nothing on stdout and the folder's files untouched (no database left); returns
    the line."""
    before = tree(folder)
    assert main(["picks", "import", *args, "--db", str(folder / "labels.db")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1, err
    assert tree(folder) == before
    return err


@pytest.fixture
def scene_line(tmp_path: Path) -> dict:
    scene = tmp_path / "box.tiff"
    write_point_map_tiff(scene, box_scene(0, 640, 512))
    ids = make_sampler(Gripper.load(DEFAULT_GRIPPER))(make_reader()(scene)).ids
    return {"scene": "box.tiff", "candidate_id": id_to_hex(int(ids[0])), "outcome": "success"}


@pytest.mark.timeout(120)
def test_a_fifo_a_device_or_a_folder_as_the_log_is_refused_at_once(tmp_path, capsys):
    fifo = tmp_path / "picks.jsonl"
    os.mkfifo(fifo)  # nobody writes it: reading it would block forever
    err = refused_in_one_line([str(fifo)], tmp_path, capsys)
    assert f"{fifo}: is a FIFO, not a regular file" in err
    err = refused_in_one_line(["/dev/zero"], tmp_path, capsys)  # endless: reading it whole never ends
    assert "/dev/zero: is a device, not a regular file" in err
    folder = tmp_path / "logs"
    folder.mkdir()
    assert f"{folder}: is a folder" in refused_in_one_line([str(folder)], tmp_path, capsys)


@pytest.mark.parametrize(
    ("kept", "problem"),
    [
        ('"grip_force_n": 1e400', "2: grip_force_n: 1e400 is not a finite number"),
        ('"serial": ' + "9" * 5000, "2: serial: an integer of 5,000 digits is outside the 64-bit integer range"),
        ('"cell": {"offsets_m": [0.1, -1e400]}', "2: cell.offsets_m[1]: -1e400 is not a finite number"),
    ],
)
def test_a_kept_number_out_of_range_refuses_the_log_in_one_line_naming_line_and_key(
    tmp_path, scene_line, capsys, kept, problem
):
    log = tmp_path / "picks.jsonl"
    bad = json.dumps(scene_line)[:-1] + ", " + kept + "}"
    log.write_text(json.dumps({**scene_line, "attempt": 1}) + "\n" + bad + "\n")
    err = refused_in_one_line([str(log)], tmp_path, capsys)
    assert f"{log}:{problem}" in err and "nothing imported" in err


def test_a_line_over_the_cap_is_refused_in_one_line_and_skipped_with_skip_bad(tmp_path, scene_line, capsys):
    log = tmp_path / "picks.jsonl"
    long = {**scene_line, "attempt": 2, "note": "x" * picklog.MAX_LINE_BYTES}
    log.write_text(json.dumps({**scene_line, "attempt": 1}) + "\n" + json.dumps(long) + "\n")
    err = refused_in_one_line([str(log)], tmp_path, capsys)
    assert f"{log}:2: longer than 65,536 bytes" in err
    db = tmp_path / "labels.db"
    assert main(["picks", "import", str(log), "--db", str(db), "--json", "--skip-bad"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert (out["imported"], [s["line"] for s in out["skipped"]]) == (1, [2])
