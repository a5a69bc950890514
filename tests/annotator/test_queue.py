from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from annotator.queue import (
    FEASIBLE,
    INFEASIBLE,
    NONE,
    ORDERS,
    CandidateFilter,
    order_indices,
    queue_indices,
)
from store.errors import ConfigError

scores_st = arrays(np.float32, st.integers(0, 60), elements=st.floats(0, 1, width=32))


@given(scores_st, st.sampled_from(ORDERS), st.integers(0, 5))
def test_every_order_is_a_permutation(scores, order, seed):
    idx = order_indices(scores, order, seed)
    assert sorted(idx.tolist()) == list(range(len(scores)))


@given(scores_st)
def test_uncertain_first_means_nearest_half_first(scores):
    d = np.abs(scores[order_indices(scores, "uncertain")].astype(np.float64) - 0.5)
    assert np.all(np.diff(d) >= 0)


@given(scores_st)
def test_score_order_is_best_first(scores):
    assert np.all(np.diff(scores[order_indices(scores, "score")]) <= 0)


def test_random_is_fixed_per_seed_and_differs_between_seeds():
    s = np.linspace(0, 1, 50)
    assert np.array_equal(order_indices(s, "random", 1), order_indices(s, "random", 1))
    assert not np.array_equal(order_indices(s, "random", 1), order_indices(s, "random", 2))
    assert np.array_equal(order_indices(s, "scene"), np.arange(50))


def test_unknown_order_is_refused():
    with pytest.raises(ConfigError, match="queue order 'best'"):
        order_indices(np.zeros(3), "best")


def test_filter_by_label_score_source_and_operator():
    scores = np.array([0.1, 0.5, 0.9, 0.7])
    codes = np.array([NONE, FEASIBLE, INFEASIBLE, FEASIBLE], np.int8)
    sources = np.array(["", "human", "robot", "human"], object)
    ana = np.array([NONE, FEASIBLE, NONE, NONE], np.int8)
    f = CandidateFilter(label="feasible", score_range=(0.6, 1.0))
    assert f.mask(scores, codes, sources, None).tolist() == [False, False, False, True]
    assert CandidateFilter(source="robot").mask(scores, codes, sources, None).tolist() == [False, False, True, False]
    assert CandidateFilter(operator="ana").mask(scores, codes, sources, ana).tolist() == [False, True, False, False]
    q = queue_indices(scores, codes, sources, None, "score", CandidateFilter(label="labelled"))
    assert q.tolist() == [2, 3, 1]


@pytest.mark.parametrize(
    ("kwargs", "message"), [({"label": "good"}, "label filter"), ({"score_range": (0.8, 0.2)}, "score range")]
)
def test_bad_filters_are_refused(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        CandidateFilter(**kwargs)
