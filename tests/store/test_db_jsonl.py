"""JSON Lines import and export of label events: fields, all-or-nothing, duplicates."""

from __future__ import annotations

import json

import pytest

from store.candidates import id_to_hex
from store.db import ImportFormatError, LabelStore, NotFoundError
from store.scene import sha256_file
from tests.store.db_helpers import seeded


@pytest.fixture
def store(tmp_path):
    with LabelStore.open(tmp_path / "a.db") as s:
        yield s


@pytest.fixture
def cands(store):
    return seeded(store, 2, 5)


def line(candidate, **fields):
    return json.dumps({"candidate": id_to_hex(int(candidate)), "label": "feasible", "operator": "ana", **fields})


def test_import_minimal_lines_with_defaults(store, cands):
    result = store.import_labels([line(cands[0].ids[0]), "", line(cands[1].ids[1], label="skip", source="robot")])
    assert (result.imported, result.duplicates) == (2, 0)
    first, second = store.events()
    assert first.source == "import" and first.created_at.endswith("Z")
    assert (second.label, second.source) == ("skip", "robot")


def test_time_is_normalised_to_utc_milliseconds(store, cands):
    store.import_labels([line(cands[0].ids[0], time="2026-03-01T12:00:00.123456+02:00")])
    assert store.events()[0].created_at == "2026-03-01T10:00:00.123Z"


def test_export_writes_every_field_and_records_the_export(store, cands, tmp_path):
    c = cands[0]
    store.append_label(c.ids[0], "feasible", "ana", model_version="m1", note="edge", failure_cause="slip")
    store.append_label(c.ids[1], "infeasible", "ana")
    store.undo_last("ana")
    path = tmp_path / "out" / "labels.jsonl"
    record = store.export_labels(path)
    (only,) = [json.loads(x) for x in path.read_text().splitlines()]
    assert only == {
        "candidate": id_to_hex(int(c.ids[0])),
        "scene_id": c.scene_id,
        "label": "feasible",
        "operator": "ana",
        "time": store.events()[0].created_at,
        "source": "human",
        "model_version": "m1",
        "note": "edge",
        "failure_cause": "slip",
    }
    assert (record.count, record.sha256, record.what) == (1, sha256_file(path), "label_events")
    assert store.exports() == [record]


def test_importing_the_same_file_twice_adds_nothing(store, cands, tmp_path):
    store.append_label(cands[0].ids[0], "feasible", "ana")
    path = tmp_path / "labels.jsonl"
    store.export_labels(path)
    assert store.import_labels(path).duplicates == 1
    assert len(store.events()) == 1


BAD_LINES = [
    ("{not json", "not valid JSON"),
    ('["a list"]', "expected a JSON object"),
    ('{"candidate": "00000000000000aa", "label": "feasible"}', "missing field"),
    ('{"candidate": "xyz", "label": "feasible", "operator": "a"}', "16 hex digits"),
    ('{"candidate": "00000000000000aa", "label": "good", "operator": "a"}', "label must be"),
    ('{"candidate": "00000000000000aa", "label": "skip", "operator": ""}', "operator"),
    ('{"candidate": "00000000000000aa", "label": "skip", "operator": "a", "source": "x"}', "source must be"),
    ('{"candidate": "00000000000000aa", "label": "skip", "operator": "a", "time": "yesterday"}', "time"),
    ('{"candidate": "00000000000000aa", "label": "skip", "operator": "a", "time": "2026-01-01T00:00:00"}', "timezone"),
    ('{"candidate": "00000000000000aa", "label": "skip", "operator": "a", "lable": "x"}', "unknown field"),
    ('{"candidate": "00000000000000aa", "label": "skip", "operator": "a", "note": 3}', "note must be"),
    ('{"candidate": "00000000000000aa", "label": "skip", "operator": "a"}', "not in the database"),
]


@pytest.mark.parametrize(("bad", "problem"), BAD_LINES)
def test_a_bad_line_names_file_and_line_and_nothing_is_written(store, cands, tmp_path, bad, problem):
    path = tmp_path / "labels.jsonl"
    path.write_text("\n".join([line(cands[0].ids[0]), line(cands[0].ids[1]), bad, line(cands[0].ids[2])]) + "\n")
    with pytest.raises(ImportFormatError) as info:
        store.import_labels(path)
    message = str(info.value)
    assert message.startswith(f"{path}:3: ") and problem in message and "\n" not in message
    assert store.events() == []


def test_a_scene_id_that_does_not_match_is_refused(store, cands):
    with pytest.raises(ImportFormatError, match=r"<input>:1: .*belongs to scene"):
        store.import_labels([line(cands[0].ids[0], scene_id=cands[1].scene_id)])
    assert store.events() == []


def test_missing_file_is_not_found(store, tmp_path):
    with pytest.raises(NotFoundError, match="no such label file"):
        store.import_labels(tmp_path / "none.jsonl")


def test_export_of_one_operator_and_scene(store, cands, tmp_path):
    store.append_label(cands[0].ids[0], "feasible", "ana")
    store.append_label(cands[1].ids[0], "feasible", "ana")
    store.append_label(cands[0].ids[1], "feasible", "ben")
    assert store.export_labels(tmp_path / "a.jsonl", operator="ana").count == 2
    assert store.export_labels(tmp_path / "b.jsonl", operator="ana", scene_id=cands[0].scene_id).count == 1
