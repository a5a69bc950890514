"""Pick logs: the format round-trips, every bad field is one error naming its line, no input makes a traceback."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from store.picklog import (
    SIM_REASON_CAUSES,
    PickLogError,
    PickRecord,
    cause_for_reason,
    check_lines,
    parse_lines,
    read_pick_log,
    write_pick_log,
)

POSE = np.eye(4).tolist()
GOOD = {"scene": "scenes/tee-00000.tif", "candidate_id": "00000000000000ab", "outcome": "success"}


def _one(record: dict) -> PickRecord:
    return parse_lines([json.dumps(record)], "log.jsonl")[0]


def test_a_full_record_round_trips_through_a_file(tmp_path):
    records = [
        PickRecord(
            scene="a.tif",
            outcome="failure",
            T_camera_gripper=np.eye(4),
            width_m=0.03,
            failure_cause="slipped",
            time="2026-12-16T10:00:00.000Z",
            model_version="m1",
            approach="4dof",
            width_at_close_m=0.0,
            attempt=3,
            cycle="c1",
            extra={"part": "tee", "score": 0.5},
        ),
        PickRecord(scene="sha256:" + "0" * 64, outcome="success", candidate_id="00000000000000ab"),
    ]
    path = tmp_path / "log.jsonl"
    write_pick_log(path, records)
    back = read_pick_log(path)
    assert [r.to_json() for r in back] == [r.to_json() for r in records]
    assert back[0].extra == {"part": "tee", "score": 0.5} and back[1].scene_is_hash
    assert back[0].scene_path(path) == tmp_path / "a.tif"


def test_time_is_normalised_to_utc_and_defaults_fill_in():
    record = _one({**GOOD, "time": "2026-12-16T11:00:00+01:00"})
    assert record.time == "2026-12-16T10:00:00.000Z" and record.approach == "6dof"


BAD_FIELDS = [
    ("scene", {"scene": ""}),
    ("scene", {"scene": 5}),
    ("outcome", {"outcome": "maybe"}),
    ("candidate_id", {"candidate_id": "xyz"}),
    ("T_camera_gripper", {"candidate_id": None, "T_camera_gripper": [[1, 0, 0]], "width_m": 0.02}),
    ("T_camera_gripper", {"candidate_id": None, "T_camera_gripper": (2 * np.eye(4)).tolist(), "width_m": 0.02}),
    ("T_world_gripper", {"candidate_id": None, "T_world_gripper": [[1, 0, 0, 0]] * 4, "width_m": 0.02}),
    ("width_m", {"candidate_id": None, "T_camera_gripper": POSE}),
    ("width_m", {"width_m": -0.01}),
    ("failure_cause", {"failure_cause": "missed"}),  # on a success
    ("failure_cause", {"outcome": "failure", "failure_cause": 3}),
    ("time", {"time": "yesterday"}),
    ("time", {"time": "2026-12-16T10:00:00"}),
    ("time", {"time": "0001-01-01T00:00:00+01:00"}),
    ("time", {"time": "2300-01-01T00:00:00Z"}),
    ("model_version", {"model_version": 1}),
    ("approach", {"approach": "5dof"}),
    ("width_at_close_m", {"width_at_close_m": "wide"}),
    ("attempt", {"attempt": -1}),
    ("cycle", {"cycle": True}),
    ("T_camera_gripper", {"T_camera_gripper": POSE, "width_m": 0.02}),  # two poses
]


@pytest.mark.parametrize(("field", "change"), BAD_FIELDS)
def test_every_bad_field_is_one_error_naming_the_line_and_the_field(field, change):
    lines = [json.dumps(GOOD), "", json.dumps({**GOOD, **change})]
    with pytest.raises(PickLogError) as caught:
        parse_lines(lines, "log.jsonl")
    assert caught.value.line == 3 and caught.value.field == field
    assert str(caught.value).startswith(f"log.jsonl:3: {field}: ")


@pytest.mark.parametrize("key", ["scene", "outcome"])
def test_a_missing_required_field_is_named(key):
    record = {k: v for k, v in GOOD.items() if k != key}
    with pytest.raises(PickLogError, match=rf"log\.jsonl:1: {key}: missing"):
        parse_lines([json.dumps(record)], "log.jsonl")


def test_check_lines_keeps_the_good_lines_and_names_every_bad_one():
    lines = [json.dumps(GOOD), "{not json", json.dumps({**GOOD, "outcome": 1}), json.dumps({**GOOD, "x": 1})]
    good, bad = check_lines(lines, "log")
    assert [n for n, _ in good] == [1, 4] and good[1][1].extra == {"x": 1}
    assert [e.line for e in bad] == [2, 3]


def test_non_utf8_and_nan_are_errors_not_tracebacks(tmp_path):
    path = tmp_path / "log.jsonl"
    path.write_bytes(json.dumps(GOOD).encode() + b"\n\xff\xfe\n")
    with pytest.raises(PickLogError, match=r"log\.jsonl:2: not UTF-8"):
        read_pick_log(path)
    with pytest.raises(PickLogError, match=":1: not valid JSON"):
        parse_lines(['{"scene": "a", "outcome": "success", "candidate_id": "00000000000000ab", "width_m": NaN}'], "x")


def test_every_simulation_reason_has_a_cause():
    from sim.labels import REASONS

    assert cause_for_reason("feasible") is None
    for reason in REASONS[1:]:
        assert cause_for_reason(reason) in ("missed", "slipped", "collision")
    assert set(SIM_REASON_CAUSES) >= set(REASONS[1:])


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
_keys = st.sampled_from(["scene", "candidate_id", "T_camera_gripper", "T_world_gripper", "width_m", "outcome",
                         "failure_cause", "time", "approach", "attempt", "cycle", "width_at_close_m", "other"])  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_keys, _json, max_size=8) | _json, st.binary(max_size=40))
def test_fuzz_finds_no_traceback(record, raw):
    for line in (json.dumps(record), json.dumps({**GOOD, **record}) if isinstance(record, dict) else "[]"):
        good, bad = check_lines([line], "fuzz")
        assert len(good) + len(bad) == 1
    good, bad = check_lines([raw], "fuzz")
    assert len(good) + len(bad) <= 1
