"""The labelling queue: orders, what counts as labelled, and the resumed labelled prefix."""

from __future__ import annotations

import numpy as np
import pytest

from store.db import LabelStore
from tests.store.db_helpers import seeded


@pytest.fixture
def store(tmp_path):
    with LabelStore.open(tmp_path / "q.db") as s:
        yield s


@pytest.fixture
def world(store):
    """Three scenes of 20 candidates; model m1 scores them evenly in [0, 1]."""
    parts = seeded(store, 3, 20)
    ids = np.concatenate([c.ids for c in parts])
    scores = np.random.default_rng(1).permutation(np.linspace(0, 1, len(ids)))
    store.add_predictions("m1", ids, scores)
    return parts, ids, scores


def reference(ids, keys, exclude=(), limit=50):
    order = np.lexsort((ids, keys))
    return [int(ids[i]) for i in order if int(ids[i]) not in set(exclude)][:limit]


def test_uncertain_order_is_nearest_half_first(store, world):
    _, ids, scores = world
    assert store.queue("ana", "uncertain", limit=10) == reference(ids, np.abs(scores - 0.5), limit=10)


def test_score_order_is_highest_first(store, world):
    _, ids, scores = world
    assert store.queue("ana", "score", limit=10) == reference(ids, -scores, limit=10)


def test_labelled_and_skipped_candidates_leave_the_operators_queue_only(store, world):
    _, ids, scores = world
    first = store.queue("ana", limit=3)
    store.append_label(first[0], "feasible", "ana")
    store.append_label(first[1], "skip", "ana")
    assert store.queue("ana", limit=3) == reference(ids, np.abs(scores - 0.5), first[:2], limit=3)
    assert store.queue("ben", limit=3) == first


def test_an_undone_label_returns_to_the_queue(store, world):
    first = store.queue("ana", limit=5)
    for i in first[:3]:
        store.append_label(i, "infeasible", "ana")
    assert store.queue("ana", limit=2) == first[3:5]
    store.undo_last("ana", candidate_id=first[0])
    assert store.queue("ana", limit=2) == [first[0], first[3]]


def test_queue_resumes_correctly_when_another_process_labels_and_undoes(store, world, tmp_path):
    _, ids, scores = world
    keys = np.abs(scores - 0.5)
    assert len(store.queue("ana", limit=5)) == 5  # remembers where ana's labelled prefix ends
    with LabelStore.open(tmp_path / "q.db") as other:
        done = other.queue("ana", limit=8)
        for i in done:
            other.append_label(i, "feasible", "ana")
        assert store.queue("ana", limit=4) == reference(ids, keys, done, limit=4)
        other.undo_last("ana", candidate_id=done[2])
        assert store.queue("ana", limit=2) == [done[2], *reference(ids, keys, done, limit=1)]


def test_new_predictions_reorder_the_queue(store, world):
    _, ids, scores = world
    for i in store.queue("ana", limit=10):
        store.append_label(i, "feasible", "ana")
    store.queue("ana", limit=1)
    labelled = store.current_labels(operator="ana")
    store.add_predictions("m1", ids, 1 - scores**2)
    assert store.queue("ana", limit=5) == reference(ids, np.abs(1 - scores**2 - 0.5), labelled, limit=5)


def test_latest_model_is_the_default_and_a_version_can_be_chosen(store, world):
    _, ids, scores = world
    store.add_predictions("m2", ids[:5], np.full(5, 0.5))
    assert set(store.queue("ana", limit=5)) == {int(i) for i in ids[:5]}
    assert store.queue("ana", limit=5, model_version="m1") == reference(ids, np.abs(scores - 0.5), limit=5)


def test_scene_filter(store, world):
    parts, ids, scores = world
    scene = parts[1]
    mine = np.isin(ids, scene.ids)
    got = store.queue("ana", "uncertain", limit=100, scene_id=scene.scene_id)
    assert got == reference(ids[mine], np.abs(scores[mine] - 0.5), limit=100)
    store.append_label(got[0], "feasible", "ana")
    assert store.queue("ana", "uncertain", limit=100, scene_id=scene.scene_id) == got[1:]


def test_scene_order_walks_scenes_best_quality_first(store, world):
    parts, _, _ = world
    for i in parts[0].ids:
        store.append_label(i, "feasible", "ana")
    got = store.queue("ana", "scene", limit=25)
    expected = [*reference(parts[1].ids, -parts[1].quality), *reference(parts[2].ids, -parts[2].quality)][:25]
    assert got == expected


def test_random_order_is_seeded_and_covers_everything(store, world):
    _, ids, _ = world
    a = store.queue("ana", "random", limit=100, seed=3)
    assert a == store.queue("ana", "random", limit=100, seed=3)
    assert sorted(a) == sorted(int(i) for i in ids)
    assert store.queue("ana", "random", limit=10, seed=4) != a[:10]


def test_without_predictions_sampler_quality_orders(store):
    parts = seeded(store, 2, 10)
    ids = np.concatenate([c.ids for c in parts])
    quality = np.concatenate([c.quality for c in parts])
    assert store.queue("ana", "uncertain", limit=7) == reference(ids, -quality, limit=7)
    store.append_label(store.queue("ana", limit=1)[0], "skip", "ana")
    assert store.queue("ana", "score", limit=7) == reference(ids, -quality, limit=8)[1:]


def test_a_fully_labelled_queue_is_empty_until_something_is_undone(store, world):
    _, ids, _ = world
    store.append_labels(ids, ["feasible"] * len(ids), "ana", source="human")
    assert store.queue("ana") == []
    assert store.queue("ana") == []
    store.undo_last("ana", candidate_id=int(ids[7]))
    assert store.queue("ana") == [int(ids[7])]


@pytest.mark.parametrize(
    ("sql", "index"),
    [
        ("by_prediction:uncertain", "predictions_uncertainty (model_version=? AND (uncertainty,candidate_id)>(?,?))"),
        ("by_prediction:score", "predictions_score (model_version=? AND (neg_score,candidate_id)>(?,?))"),
        ("by_quality:", "candidates_quality (neg_quality>?)"),
        ("by_quality:scene", "candidates_scene_quality (scene_id=? AND neg_quality>?)"),
    ],
)
def test_queue_queries_walk_their_index_without_sorting(store, world, sql, index):
    from store.db import queue_sql

    name, arg = sql.split(":")
    query = getattr(queue_sql, name)(arg or None)
    params = {"operator": "ana", "limit": 5, "k1": 0.0, "k2": 0, "scene": "s", "model_version": "m1"}
    plan = " | ".join(row[3] for row in store.db.execute("EXPLAIN QUERY PLAN " + query, params).fetchall())
    assert index in plan and "TEMP B-TREE" not in plan
    assert "COVERING INDEX label_events_current (candidate_id=? AND operator=?)" in plan


@pytest.mark.parametrize("order", ["uncertain", "score", "random", "scene"])
def test_without_overlap_anyones_label_removes_a_candidate(store, world, order):
    first = store.queue("ana", order, limit=4, seed=2, overlap=False)
    store.append_label(first[0], "feasible", "ben")
    store.append_label(first[1], "skip", "carl")
    assert store.queue("ana", order, limit=2, seed=2, overlap=False) == first[2:4]
    assert store.queue("ana", order, limit=4, seed=2) == first
    store.undo_last("ben")
    assert store.queue("ana", order, limit=2, seed=2, overlap=False) == [first[0], first[2]]
