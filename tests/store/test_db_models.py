"""Predictions, models, robot picks and exports."""

from __future__ import annotations

import numpy as np
import pytest

from store.db import ModelRecord, NotFoundError, StoreError
from tests.store.db_helpers import seeded


@pytest.fixture
def cands(store):
    (c,) = seeded(store, 1, 5)
    return c


def test_predictions_round_trip_and_replace(store, cands):
    approach = np.tile([0.0, 0.0, 1.0], (5, 1))
    assert store.add_predictions("m1", cands.ids, np.linspace(0, 1, 5), approach) == 5
    store.add_predictions("m1", cands.ids[:2], [0.9, 0.8])
    ids, scores, vectors = store.predictions("m1")
    order = np.argsort(cands.ids)
    assert np.array_equal(ids, cands.ids[order])
    expected = np.linspace(0, 1, 5).astype(np.float32)
    expected[:2] = [0.9, 0.8]
    assert np.allclose(scores, expected[order])
    replaced = np.isin(ids, cands.ids[:2])
    assert np.isnan(vectors[replaced]).all() and np.array_equal(vectors[~replaced], approach[:3])
    assert store.latest_model_version() == "m1"
    assert store.stats()["predictions"] == {"m1": 5}


@pytest.mark.parametrize("scores", [[0.5, 0.5, 0.5, 0.5, 1.5], [0.5, 0.5, np.nan, 0.5, 0.5], [0.5, 0.5]])
def test_bad_scores_are_refused(store, cands, scores):
    with pytest.raises(ValueError, match="scores"):
        store.add_predictions("m1", cands.ids, scores)
    assert store.predictions("m1")[0].size == 0


def test_predictions_for_unknown_candidates_are_refused_whole(store, cands):
    with pytest.raises(NotFoundError):
        store.add_predictions("m1", [*cands.ids[:2], 42], [0.1, 0.2, 0.3])
    assert store.predictions("m1")[0].size == 0


def test_models_with_lineage(store):
    parent = store.add_model(ModelRecord("m1", "ckpt/m1.safetensors", "ab" * 32, {"lr": 1e-3}, {"ap": 0.8}))
    child = store.add_model(ModelRecord("m2", "ckpt/m2.safetensors", "cd" * 32, parent_version="m1"))
    assert parent.created_at and child.parent_version == "m1"
    assert store.model("m1").config == {"lr": 1e-3} and [m.version for m in store.models()] == ["m1", "m2"]
    with pytest.raises(StoreError, match="already"):
        store.add_model(ModelRecord("m1", "x", "y"))
    with pytest.raises(NotFoundError, match="parent"):
        store.add_model(ModelRecord("m3", "x", "y", parent_version="m0"))


def test_picks(store, cands):
    pick = store.add_pick(cands.ids[0], False, "m1", failure_cause="slipped", time="2026-01-02T03:04:05Z")
    store.add_pick(cands.ids[1], True)
    assert store.picks(cands.ids[0]) == [pick]
    assert pick.created_at == "2026-01-02T03:04:05.000Z"
    assert store.stats()["picks"] == {"total": 2, "success": 1}
    with pytest.raises(NotFoundError):
        store.add_pick(7, True)


def test_record_export_hashes_the_file(store, tmp_path):
    path = tmp_path / "crops.npz"
    path.write_bytes(b"crops")
    record = store.record_export("crops", path, 3)
    assert store.exports() == [record] and len(record.sha256) == 64
