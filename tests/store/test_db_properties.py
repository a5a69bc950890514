"""Property tests: arbitrary label histories round-trip through the store and through JSON Lines."""

from __future__ import annotations

import json
import tempfile
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from store.candidates import id_to_hex
from store.db import LABELS, SOURCES, LabelStore
from store.operators import operator_problem
from tests.store.db_helpers import seeded

N_CANDIDATES = 6
text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
optional_text = st.none() | text
operators = st.sampled_from(["ana", "ben"]) | st.text(min_size=1, max_size=8).filter(
    lambda s: s.strip() == s and operator_problem(s) is None
)

label_action = st.tuples(
    st.just("label"),
    st.integers(0, N_CANDIDATES - 1),
    st.sampled_from(LABELS),
    operators,
    st.sampled_from(SOURCES),
    optional_text,
    optional_text,
    optional_text,
)
undo_action = st.tuples(st.just("undo"), operators, st.none() | st.integers(0, N_CANDIDATES - 1))
histories = st.lists(label_action | undo_action, max_size=25)
PROPERTY = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def new_store() -> tuple[LabelStore, list[int]]:
    store = LabelStore.open(":memory:")
    (candidates,) = seeded(store, 1, N_CANDIDATES)
    return store, [int(i) for i in candidates.ids]


def replay(store: LabelStore, ids: list[int], history) -> dict[tuple[int, str], list]:
    """Apply ``history`` to ``store`` and to a plain model: (candidate, operator) -> stack of events."""
    stacks: dict[tuple[int, str], list] = {}
    for action in history:
        if action[0] == "label":
            _, k, label, operator, source, model_version, note, cause = action
            event = store.append_label(ids[k], label, operator, source, model_version, note, cause)
            assert store.event(event.id) == event
            assert (event.label, event.operator, event.source) == (label, operator, source)
            assert (event.model_version, event.note, event.failure_cause) == (model_version, note, cause)
            stacks.setdefault((ids[k], operator), []).append(event)
        else:
            _, operator, k = action
            mine = {key: s for key, s in stacks.items() if key[1] == operator and s and (k is None or key[0] == ids[k])}
            undo = store.undo_last(operator, None if k is None else ids[k])
            if not mine:
                assert undo is None
                continue
            key = max(mine, key=lambda key: mine[key][-1].id)
            assert undo is not None and undo.undoes_event_id == stacks[key].pop().id
    return stacks


def expected_labels(stacks, operator=None) -> dict[int, str]:
    if operator is not None:
        return {c: s[-1].label for (c, o), s in stacks.items() if o == operator and s}
    opinions: dict[int, set[str]] = {}
    for (c, _), s in stacks.items():
        if s:
            opinions.setdefault(c, set()).add(s[-1].label)
    overall = {}
    for c, labels in opinions.items():
        real = labels - {"skip"}
        overall[c] = "skip" if not real else real.pop() if len(real) == 1 else "disputed"
    return overall


@PROPERTY
@given(histories)
def test_label_history_round_trips_through_the_store_and_json_lines(history):
    store, ids = new_store()
    stacks = replay(store, ids, history)
    operators_seen = {o for (_, o) in stacks}
    scene_id = store.candidate_scene(ids[0])
    assert store.current_labels() == expected_labels(stacks) == store.current_labels(scene_id=scene_id)
    for operator in operators_seen:
        expected = expected_labels(stacks, operator)
        assert store.current_labels(operator=operator) == expected
        assert store.current_labels(scene_id=scene_id, operator=operator) == expected
    effective = sorted((e for s in stacks.values() for e in s), key=lambda e: e.id)
    assert store.recent_events("ana", limit=100) == [e for e in reversed(effective) if e.operator == "ana"]

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "labels.jsonl"
        assert store.export_labels(path).count == len(effective)
        copy, copy_ids = new_store()
        assert copy_ids == ids
        assert copy.import_labels(path).imported == len(effective)
    assert [strip(e) for e in copy.events()] == [strip(e) for e in effective]
    assert copy.current_labels() == store.current_labels()
    for operator in operators_seen:
        assert copy.current_labels(operator=operator) == store.current_labels(operator=operator)
    store.close()
    copy.close()


def strip(e):
    """An event without its id (ids differ between databases)."""
    return (e.candidate_id, e.label, e.operator, e.created_at, e.source, e.model_version, e.note, e.failure_cause)


moments = st.datetimes(datetime(2000, 1, 1), datetime(2100, 1, 1)).map(
    lambda d: d.replace(microsecond=d.microsecond // 1000 * 1000)
)
zones = st.sampled_from([UTC, timezone(timedelta(hours=2)), timezone(timedelta(hours=-5, minutes=-30))])
records = st.fixed_dictionaries(
    {
        "candidate": st.integers(0, N_CANDIDATES - 1),
        "label": st.sampled_from(LABELS),
        "operator": operators,
        "time": st.tuples(moments, zones),
        "source": st.sampled_from(SOURCES),
        "model_version": optional_text,
        "note": optional_text,
        "failure_cause": optional_text,
    }
)


@PROPERTY
@given(st.lists(records, max_size=20, unique_by=lambda r: (r["candidate"], r["operator"], r["time"][0])))
def test_imported_lines_export_unchanged_in_time_order(lines):
    store, ids = new_store()
    scene_id = store.candidate_scene(ids[0])
    rendered = []
    for r in lines:
        moment, zone = r["time"]
        local = moment.replace(tzinfo=UTC).astimezone(zone)
        record = {**r, "candidate": id_to_hex(ids[r["candidate"]]), "scene_id": scene_id, "time": local.isoformat()}
        utc = moment.strftime("%Y-%m-%dT%H:%M:%S.") + f"{moment.microsecond // 1000:03d}Z"
        rendered.append((json.dumps(record), {**record, "time": utc}))
    assert store.import_labels([text for text, _ in rendered]).imported == len(lines)
    exported = [json.loads(x) for x in store.label_lines()]
    expected = [want for _, want in sorted(rendered, key=lambda pair: pair[1]["time"])]
    assert exported == expected
    store.close()
