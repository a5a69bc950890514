"""``binpick db``: init, stats --json, relink, import-labels / export-labels, errors as one line."""

from __future__ import annotations

import json

import pytest

from cli.main import main
from store.candidates import id_to_hex
from store.db import LabelStore
from tests.store.db_helpers import make_scene, seeded


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "labels.db"
    assert main(["db", "init", "--db", str(path)]) == 0
    return path


@pytest.fixture
def ids(db):
    with LabelStore.open(db) as store:
        parts = seeded(store, 2, 4)
    return [int(i) for c in parts for i in c.ids]


def stats(db, capsys, *extra):
    capsys.readouterr()
    assert main(["db", "stats", "--db", str(db), "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_init_prints_the_schema_version_and_is_repeatable(db, capsys):
    capsys.readouterr()
    assert main(["db", "init", "--db", str(db)]) == 0
    version = LabelStore.latest_schema_version()
    assert f"schema version {version} (of {version})" in capsys.readouterr().out


def test_stats_json_keys(db, ids, capsys):
    with LabelStore.open(db) as store:
        store.append_label(ids[0], "feasible", "ana")
        store.append_label(ids[0], "infeasible", "ben")
        store.append_label(ids[1], "feasible", "robot", source="robot")
    got = stats(db, capsys, "--target", "10")
    assert {"scenes", "candidates", "label_events", "labelled_candidates", "disagreements", "progress"} <= set(got)
    assert (got["scenes"], got["candidates"]) == (2, 8)
    assert got["label_events"]["by_source"] == {"human": 2, "robot": 1}
    assert got["label_events"]["by_operator"] == {"ana": 1, "ben": 1, "robot": 1}
    assert (got["labelled_candidates"], got["disagreements"]) == (2, 1)
    assert got["progress"] == {"target": 10, "labelled": 2, "fraction": 0.2}
    assert stats(db, capsys)["progress"]["target"] == 24000


def test_stats_table(db, ids, capsys):
    capsys.readouterr()
    assert main(["db", "stats", "--db", str(db)]) == 0
    assert "progress.target" in capsys.readouterr().out


def test_export_then_import_into_another_database(db, ids, tmp_path, capsys):
    with LabelStore.open(db) as store:
        store.append_label(ids[2], "infeasible", "ana", note="bin wall")
    out = tmp_path / "labels.jsonl"
    assert main(["db", "export-labels", str(out), "--db", str(db)]) == 0
    other = tmp_path / "other.db"
    with LabelStore.open(other) as store:
        seeded(store, 2, 4)
    capsys.readouterr()
    assert main(["db", "import-labels", str(out), "--db", str(other), "--dry-run"]) == 0
    assert "would import 1 label events" in capsys.readouterr().out
    assert stats(other, capsys)["label_events"]["total"] == 0
    assert main(["db", "import-labels", str(out), "--db", str(other)]) == 0
    assert "imported 1 label events" in capsys.readouterr().out
    with LabelStore.open(other) as store:
        assert store.current_labels(operator="ana") == {ids[2]: "infeasible"}


def test_export_to_stdout(db, ids, capsys):
    with LabelStore.open(db) as store:
        store.append_label(ids[0], "feasible", "ana")
    capsys.readouterr()
    assert main(["db", "export-labels", "-", "--db", str(db)]) == 0
    (record,) = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert record["candidate"] == id_to_hex(ids[0])


def test_bad_import_is_one_line_exit_2_and_writes_nothing(db, ids, tmp_path, capsys):
    path = tmp_path / "bad.jsonl"
    good = json.dumps({"candidate": id_to_hex(ids[0]), "label": "feasible", "operator": "ana"})
    path.write_text(good + "\n" + good.replace("feasible", "maybe") + "\n")
    capsys.readouterr()
    assert main(["db", "import-labels", str(path), "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}:2:" in err and "label must be" in err
    assert stats(db, capsys)["label_events"]["total"] == 0


def test_commands_on_a_missing_database_fail_in_one_line(tmp_path, capsys):
    for command in (["stats"], ["relink", str(tmp_path)], ["export-labels", str(tmp_path / "x.jsonl")]):
        assert main(["db", *command, "--db", str(tmp_path / "none.db")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "binpick db init" in err
    assert not (tmp_path / "none.db").exists()


def test_relink_reports_moved_and_missing_scenes(db, tmp_path, capsys):
    capture = tmp_path / "a.zip"
    capture.write_bytes(b"capture" * 100)
    with LabelStore.open(db) as store:
        scene_id = store.add_scene(make_scene(0, path=capture))
        lost = tmp_path / "lost.zip"
        lost.write_bytes(b"lost")
        store.add_scene(make_scene(1, path=lost))
        lost.unlink()
    moved = tmp_path / "new" / "a.zip"
    moved.parent.mkdir()
    capture.rename(moved)
    capsys.readouterr()
    assert main(["db", "relink", str(tmp_path / "new"), "--db", str(db)]) == 0
    captured = capsys.readouterr()
    assert f"relinked {scene_id}" in captured.out and "still missing" in captured.err
    with LabelStore.open(db) as store:
        assert store.scene(scene_id).path == moved


def test_unknown_subcommand_exits_2(db):
    with pytest.raises(SystemExit) as info:
        main(["db", "frobnicate", "--db", str(db)])
    assert info.value.code == 2


def test_import_from_stdin(db, ids, monkeypatch, capsys):
    import io

    lines = json.dumps({"candidate": id_to_hex(ids[3]), "label": "skip", "operator": "ana"}) + "\n"
    monkeypatch.setattr("sys.stdin", io.TextIOWrapper(io.BytesIO(lines.encode())))
    capsys.readouterr()
    assert main(["db", "import-labels", "-", "--db", str(db)]) == 0
    assert "<stdin>: imported 1" in capsys.readouterr().out


def test_a_newer_database_is_refused_by_every_command(db, capsys):
    import sqlite3

    conn = sqlite3.connect(db)
    conn.execute("PRAGMA user_version = 99")
    conn.close()
    capsys.readouterr()
    for command in (["init"], ["stats"]):
        assert main(["db", *command, "--db", str(db)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "newer binpick" in err


def test_export_to_a_folder_or_an_unwritable_place_is_one_line(db, ids, tmp_path, capsys):
    (tmp_path / "out").mkdir()
    (tmp_path / "file").write_text("x")
    for target, problem in ((tmp_path / "out", "is a folder"), (tmp_path / "file" / "x.jsonl", "cannot write")):
        capsys.readouterr()
        assert main(["db", "export-labels", str(target), "--db", str(db)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(target) in err and problem in err
    assert not [p for p in tmp_path.rglob("*") if ".tmp" in p.name or p.suffix == ".jsonl"]
    assert list((tmp_path / "out").iterdir()) == []


def test_import_of_a_file_that_is_not_utf8_names_the_line(db, ids, tmp_path, capsys):
    good = json.dumps({"candidate": id_to_hex(ids[0]), "label": "feasible", "operator": "ana"})
    path = tmp_path / "latin1.jsonl"
    path.write_bytes(
        b"\xef\xbb\xbf" + good.encode() + b"\n" + good.replace("ana", "Jos\u00e9").encode("latin-1") + b"\n"
    )
    capsys.readouterr()
    assert main(["db", "import-labels", str(path), "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}:2: not UTF-8 text" in err
    assert stats(db, capsys)["label_events"]["total"] == 0


@pytest.mark.parametrize("target", ["0", "-5"])
def test_stats_target_must_be_positive(db, capsys, target):
    capsys.readouterr()
    assert main(["db", "stats", "--db", str(db), "--target", target]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--target" in err


def test_a_zero_byte_database_is_refused_by_every_command_but_init(tmp_path, capsys):
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    for command in (["stats"], ["import-labels", str(tmp_path / "x.jsonl")], ["export-labels", "-"]):
        capsys.readouterr()
        assert main(["db", *command, "--db", str(empty)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(empty) in err and "empty file" in err and "db init" in err
        assert empty.stat().st_size == 0
    assert main(["db", "init", "--db", str(empty)]) == 0
    assert empty.stat().st_size > 0
    assert main(["db", "stats", "--db", str(empty)]) == 0
