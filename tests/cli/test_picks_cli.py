"""``binpick picks import|stats``: exit statuses, the bad lines by number, --json, a re-import."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from annotator.factory import make_reader, make_sampler
from cli.main import main
from cli.serve import DEFAULT_GRIPPER
from model.gripper import Gripper
from store.candidates import id_to_hex
from store.db import LabelStore
from store.write import write_point_map_tiff
from tests.annotator.synthetic import box_scene


@pytest.fixture
def log(tmp_path: Path) -> Path:
    scene = tmp_path / "box.tiff"
    write_point_map_tiff(scene, box_scene(0, 640, 512))
    ids = make_sampler(Gripper.load(DEFAULT_GRIPPER))(make_reader()(scene)).ids
    lines = [
        {"scene": "box.tiff", "candidate_id": id_to_hex(int(ids[0])), "outcome": "success", "part": "box"},
        "not json",
        {"scene": "box.tiff", "candidate_id": id_to_hex(int(ids[1])), "outcome": "failure", "failure_cause": "missed"},
        {"scene": "box.tiff", "outcome": "failure"},
    ]
    path = tmp_path / "picks.jsonl"
    path.write_text("".join((x if isinstance(x, str) else json.dumps(x)) + "\n" for x in lines))
    return path


def test_a_bad_log_exits_2_naming_every_bad_line_and_writes_nothing(log, tmp_path, capsys):
    db = tmp_path / "labels.db"
    assert main(["picks", "import", "--db", str(db), str(log)]) == 2
    err = capsys.readouterr().err
    assert f"{log}:2:" in err and f"{log}:4: candidate_id:" in err and "2 bad line(s)" in err
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("labels.db")) == [], "no new database left"
    LabelStore.open(db).close()
    assert main(["picks", "import", "--db", str(db), str(log)]) == 2
    with LabelStore.open(db) as store:  # an existing database is kept, with nothing added
        assert store.pick_attempts() == [] and store.scenes() == []


def test_skip_bad_imports_the_rest_prints_json_and_exits_1_then_a_reimport_adds_nothing(log, tmp_path, capsys):
    db = tmp_path / "labels.db"
    args = ["picks", "import", "--db", str(db), str(log), "--json", "--skip-bad"]
    assert main(args) == 1
    out = json.loads(capsys.readouterr().out)
    assert (out["imported"], out["matched"], out["duplicates"]) == (2, 2, 0)
    assert [s["line"] for s in out["skipped"]] == [2, 4]
    assert main(args) == 1
    again = json.loads(capsys.readouterr().out)
    assert (again["imported"], again["duplicates"]) == (0, 2)
    assert main(["picks", "stats", "--db", str(db), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert (stats["attempts"], stats["successes"], stats["rate"]) == (2, 1, 0.5)
    assert stats["by_cause"] == {"missed": {"failures": 1, "share": 0.5}}
    assert stats["by_part"] == {"box": {"attempts": 1, "successes": 1, "rate": 1.0}}
    assert stats["robot_agreement"]["candidates"] == 0
    assert main(["picks", "stats", "--db", str(db)]) == 0
    assert "attempts 2, successes 1 (50 %)" in capsys.readouterr().out


def test_a_missing_log_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["picks", "import", "--db", str(tmp_path / "l.db"), str(tmp_path / "none.jsonl")]) == 2
    assert "no such pick log" in capsys.readouterr().err
