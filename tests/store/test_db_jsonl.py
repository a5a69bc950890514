"""JSON Lines import and export of label events: fields, all-or-nothing, duplicates."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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


def test_importing_lines_without_time_twice_adds_nothing_but_a_changed_label_is_added(store, cands, tmp_path):
    lines = [line(cands[0].ids[0]), line(cands[0].ids[1], label="infeasible", model_version="m1")]
    assert store.import_labels(lines).imported == 2
    for _ in range(2):
        assert (store.import_labels(lines).imported, store.import_labels(lines).duplicates) == (0, 2)
    assert len(store.events()) == 2
    assert store.import_labels([line(cands[0].ids[0], label="skip")]).imported == 1
    assert store.import_labels([line(cands[0].ids[0])]).imported == 1  # back to feasible: a new event
    assert len(store.events()) == 4


@pytest.mark.parametrize(
    ("fields", "problem"),
    [
        ({"source": ""}, "source must be one of"),
        ({"source": False}, "source must be one of"),
        ({"source": 3}, "source must be one of"),
        ({"time": "9999-12-31T23:59:59.999-23:59"}, "time"),
        ({"time": "0001-01-01T00:00:00+23:59"}, "time"),
        ({"time": "1900-01-01T00:00:00Z"}, "outside the years"),
        ({"time": "2500-01-01T00:00:00Z"}, "outside the years"),
    ],
)
def test_empty_or_wrongly_typed_sources_and_extreme_times_are_refused(store, cands, fields, problem):
    with pytest.raises(ImportFormatError, match=rf"<input>:1: .*{problem}"):
        store.import_labels([line(cands[0].ids[0], **fields)])
    assert store.events() == []


def test_a_full_disk_during_an_import_is_reported_as_a_full_disk_and_writes_nothing(store, cands):
    from store.db import StoreError

    store.append_label(cands[0].ids[0], "feasible", "ana")
    pages = store._read("PRAGMA page_count")[0][0]
    store._read(f"PRAGMA max_page_count = {pages}")
    lines = [line(int(c), operator=f"op{k}", note="x" * 2000) for k, c in enumerate(cands[1].ids)]
    with pytest.raises(StoreError, match=r"the disk is full .*nothing of this write was stored"):
        store.import_labels(lines)
    store._read("PRAGMA max_page_count = 1073741823")
    assert len(store.events()) == 1


def test_an_export_the_database_cannot_record_leaves_no_file(store, cands, tmp_path):
    from store.db import StoreError

    store.append_label(cands[0].ids[0], "feasible", "ana")
    store._read("PRAGMA query_only = 1")  # a read-only database: the export's record is refused
    path = tmp_path / "labels.jsonl"
    with pytest.raises(StoreError):
        store.export_labels(path)
    assert list(tmp_path.glob("labels*")) == []


_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=8), children, max_size=3),
    max_leaves=10,
)
_FIELDS = ("candidate", "label", "operator", "scene_id", "time", "source", "model_version", "note", "failure_cause")


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    records=st.lists(
        st.dictionaries(
            st.sampled_from(_FIELDS), _JSON_VALUES | st.sampled_from(["feasible", "ana", "2026-01-01T00:00:00Z"])
        )
        | _JSON_VALUES,
        max_size=4,
    ),
    raw=st.lists(st.binary(max_size=30), max_size=2),
)
def test_fuzzed_label_lines_are_imported_or_refused_with_a_line_number_never_a_traceback(store, cands, records, raw):
    lines = [json.dumps(r).encode() for r in records] + raw
    try:
        store.import_labels(lines)
    except ImportFormatError as error:
        assert str(error).startswith("<input>:") and "\n" not in str(error)


def test_a_line_nested_too_deeply_is_refused_with_its_number(store, cands):
    with pytest.raises(ImportFormatError, match="<input>:2: JSON nested too deeply"):
        store.import_labels([line(cands[0].ids[0]), "[" * 100_000 + "]" * 100_000])
    assert store.events() == []
