"""Label events, undo, the current-label views and disagreements."""

from __future__ import annotations

import pytest

from store.db import DISPUTED, LabelError, NotFoundError
from tests.store.db_helpers import seeded


@pytest.fixture
def ids(store):
    (c,) = seeded(store, 1, 6)
    return [int(i) for i in c.ids]


def test_append_returns_the_stored_event(store, ids):
    event = store.append_label(ids[0], "feasible", "ana", model_version="m1", note="n", failure_cause="slip")
    assert store.event(event.id) == event
    assert event.created_at.endswith("Z") and len(event.created_at) == len("2026-12-14T01:17:11.123Z")
    assert (event.label, event.operator, event.source, event.model_version) == ("feasible", "ana", "human", "m1")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"label": "good"}, "label"),
        ({"source": "oracle"}, "source"),
        ({"operator": "  "}, "operator"),
        ({"operator": "a\x00b"}, "letters, digits"),
    ],
)
def test_bad_values_are_refused_and_nothing_is_written(store, ids, kwargs, match):
    args = {"candidate_id": ids[0], "label": "feasible", "operator": "ana", **kwargs}
    with pytest.raises(LabelError, match=match):
        store.append_label(**args)
    assert store.events() == []


def test_unknown_candidate_is_not_found(store, ids):
    with pytest.raises(NotFoundError, match="candidate"):
        store.append_label(12345, "feasible", "ana")
    assert store.events() == []


def test_latest_label_of_an_operator_is_current(store, ids):
    store.append_label(ids[0], "feasible", "ana")
    store.append_label(ids[0], "infeasible", "ana")
    assert store.current_labels(operator="ana") == {ids[0]: "infeasible"}
    assert store.current_labels() == {ids[0]: "infeasible"}


def test_undo_restores_the_previous_label_and_keeps_history(store, ids):
    first = store.append_label(ids[0], "feasible", "ana")
    second = store.append_label(ids[0], "infeasible", "ana")
    undo = store.undo_last("ana")
    assert undo is not None and undo.undoes_event_id == second.id and undo.candidate_id == ids[0]
    assert store.current_labels(operator="ana") == {ids[0]: "feasible"}
    assert [e.id for e in store.events(ids[0])] == [first.id, second.id, undo.id]
    store.undo_last("ana")
    assert store.current_labels(operator="ana") == {}
    assert store.undo_last("ana") is None


def test_undo_without_candidate_takes_the_operators_last_action(store, ids):
    store.append_label(ids[0], "feasible", "ana")
    store.append_label(ids[1], "feasible", "ben")
    last = store.append_label(ids[2], "skip", "ana")
    assert store.undo_last("ana").undoes_event_id == last.id
    assert store.current_labels(operator="ana") == {ids[0]: "feasible"}
    assert store.current_labels(operator="ben") == {ids[1]: "feasible"}


def test_undo_on_a_candidate_leaves_other_candidates(store, ids):
    a = store.append_label(ids[0], "feasible", "ana")
    store.append_label(ids[1], "infeasible", "ana")
    assert store.undo_last("ana", candidate_id=ids[0]).undoes_event_id == a.id
    assert store.current_labels(operator="ana") == {ids[1]: "infeasible"}


def test_an_operator_cannot_undo_another_operators_label(store, ids):
    store.append_label(ids[0], "feasible", "ana")
    assert store.undo_last("ben", candidate_id=ids[0]) is None
    assert store.current_labels() == {ids[0]: "feasible"}


def test_disagreement_between_operators_is_kept_and_listed(store, ids):
    store.append_label(ids[0], "feasible", "ana")
    store.append_label(ids[0], "infeasible", "ben")
    store.append_label(ids[1], "feasible", "ana")
    store.append_label(ids[1], "feasible", "ben")
    store.append_label(ids[2], "feasible", "ana")
    store.append_label(ids[2], "skip", "ben")  # a skip is no opinion
    assert store.current_labels() == {ids[0]: DISPUTED, ids[1]: "feasible", ids[2]: "feasible"}
    (d,) = store.disagreements()
    assert d.candidate_id == ids[0] and d.labels == {"ana": "feasible", "ben": "infeasible"}
    stats = store.stats()
    assert stats["disagreements"] == 1
    assert stats["agreement"] == {"candidates": 2, "agreeing": 1, "fraction": 0.5}
    assert stats["labelled_by_operator"] == {"ana": 3, "ben": 2}


def test_undo_resolves_a_disagreement(store, ids):
    store.append_label(ids[0], "feasible", "ana")
    store.append_label(ids[0], "infeasible", "ben")
    store.undo_last("ben")
    assert store.disagreements() == []
    assert store.current_labels() == {ids[0]: "feasible"}


def test_only_skips_give_overall_skip(store, ids):
    store.append_label(ids[0], "skip", "ana")
    assert store.current_labels() == {ids[0]: "skip"}
    assert store.stats()["labelled_candidates"] == 0


def test_current_labels_of_one_scene(store):
    a, b = seeded(store, 2, 3)
    store.append_label(a.ids[0], "feasible", "ana")
    store.append_label(b.ids[0], "infeasible", "ana")
    assert store.current_labels(scene_id=b.scene_id) == {int(b.ids[0]): "infeasible"}
    assert store.current_labels(scene_id=a.scene_id, operator="ana") == {int(a.ids[0]): "feasible"}


def test_recent_events_are_the_effective_ones_newest_first(store, ids):
    events = [store.append_label(i, "feasible", "ana") for i in ids[:4]]
    store.undo_last("ana")
    assert [e.id for e in store.recent_events("ana", limit=2)] == [events[2].id, events[1].id]


def test_batch_labels_are_all_or_nothing(store, ids):
    assert store.append_labels(ids[:3], ["feasible", "infeasible", "skip"], "sim") == 3
    with pytest.raises(NotFoundError):
        store.append_labels([ids[3], 999], ["feasible", "feasible"], "sim")
    with pytest.raises(LabelError):
        store.append_labels(ids[3:5], ["feasible", "maybe"], "sim")
    assert len(store.events()) == 3
    assert {e.source for e in store.events()} == {"synthetic"}


def test_stats_count_events_by_source_and_operator(store, ids):
    store.append_label(ids[0], "feasible", "ana")
    store.append_label(ids[1], "infeasible", "robot", source="robot")
    store.undo_last("ana")
    stats = store.stats(target=4)
    assert stats["label_events"] == {
        "total": 3,
        "undo": 1,
        "by_source": {"human": 2, "robot": 1},
        "by_operator": {"ana": 2, "robot": 1},
    }
    assert stats["labelled_candidates"] == 1
    assert stats["progress"] == {"target": 4, "labelled": 1, "fraction": 0.25}


def test_latest_events_of_a_scene(store):
    a, b = seeded(store, 2, 3)
    store.append_label(a.ids[0], "feasible", "ana")
    last = store.append_label(a.ids[0], "infeasible", "ben", model_version="m1")
    undone = store.append_label(a.ids[1], "feasible", "ana")
    store.undo_last("ana")
    other = store.append_label(b.ids[0], "skip", "ana")
    assert store.latest_events(a.scene_id) == {int(a.ids[0]): last}
    assert store.latest_events(a.scene_id, operator="ana")[int(a.ids[0])].label == "feasible"
    assert store.latest_events(b.scene_id) == {int(b.ids[0]): other}
    assert undone.id not in {e.id for e in store.latest_events(a.scene_id).values()}


def test_label_votes_group_current_labels_of_the_chosen_sources_per_candidate(store):
    first, second = seeded(store, 2, 2)
    a, b = sorted([first, second], key=lambda c: c.scene_id)
    store.append_label(int(a.ids[0]), "feasible", "bo")
    store.append_label(int(a.ids[0]), "feasible", "ana")
    store.append_label(int(a.ids[1]), "skip", "ana")
    store.append_label(int(b.ids[0]), "infeasible", "ana", source="import")
    store.append_labels(b.ids[1:], ["feasible"], "ground-truth", source="synthetic")
    rows = store.label_votes(("human", "import"))
    assert [r[0] for r in rows] == [*sorted(int(i) for i in a.ids[:2]), int(b.ids[0])]  # by scene, then id
    votes = {r[0]: r[1:] for r in rows}
    assert votes[int(a.ids[0])][:5] == (a.scene_id, 2, 0, "ana,bo", "")  # voters by name
    assert votes[int(a.ids[1])][1:3] == (0, 0)  # only skipped: a row, no votes
    assert votes[int(b.ids[0])][2] == 1 and votes[int(b.ids[0])][-1] == "import"
    assert [r[0] for r in store.label_votes(("synthetic",), scene_id=b.scene_id)] == [int(b.ids[1])]


def test_event_sources_name_every_source_appended(store, ids):
    assert store.event_sources() == []
    store.append_label(ids[0], "feasible", "ana")
    store.append_labels([ids[1]], ["infeasible"], "ground-truth", source="synthetic")
    store.undo_last("ana")
    assert store.event_sources() == ["human", "synthetic"]
