"""Leases of the shared "anyone" queue: one holder per candidate while the lease lives."""

from __future__ import annotations

import time

import pytest

from store.db import LabelStore
from tests.store.db_helpers import seeded


@pytest.fixture
def db(tmp_path):
    with LabelStore.open(tmp_path / "labels.db") as store:
        ids = [int(i) for i in seeded(store, n_scenes=1, per_scene=6)[0].ids]
        yield store, ids


def test_two_holders_get_different_candidates(db):
    store, ids = db
    assert store.claim(ids, "a") == ids[0]
    assert store.claim(ids, "b") == ids[1]
    assert store.claim(ids, "a") == ids[0]  # a keeps what it holds
    assert store.leases() == {ids[0]: "a", ids[1]: "b"}


def test_a_labelled_candidate_is_not_served(db):
    store, ids = db
    store.append_label(ids[0], "skip", "ana")
    assert store.claim(ids, "a") == ids[1]


def test_a_new_claim_releases_the_old_one(db):
    store, ids = db
    store.claim(ids, "a")
    store.claim(ids[2:], "a")
    assert store.leases() == {ids[2]: "a"}
    assert store.claim(ids, "b") == ids[0]


def test_nothing_free_leaves_the_holder_its_lease(db):
    store, ids = db
    store.claim(ids[:1], "a")
    assert store.claim(ids[:1], "b") is None
    assert store.leases() == {ids[0]: "a"}


def test_expired_leases_return_to_the_pool_and_renewal_keeps_them(db):
    store, ids = db
    store.claim(ids, "a", ttl_s=0.05)
    store.claim(ids, "b", ttl_s=60)
    assert store.renew(["b"], ttl_s=60) == 1
    time.sleep(0.1)
    assert store.leases() == {ids[1]: "b"}
    assert store.claim(ids, "c") == ids[0]


def test_release(db):
    store, ids = db
    store.claim(ids, "a")
    store.release("a")
    assert store.leases() == {}


def test_leases_are_shared_between_connections(tmp_path, db):
    store, ids = db
    with LabelStore.open(store.path) as other:
        assert store.claim(ids, "a") == ids[0]
        assert other.claim(ids, "b") == ids[1]
        v = store.data_version()
        other.append_label(ids[1], "feasible", "ben")
        assert store.data_version() != v and store.last_event_id() == 1
