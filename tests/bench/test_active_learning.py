"""The active-learning benchmark's loop: queue orders, rounds of retraining, the labels-to-reach figure;
and the section runs only when named."""

from __future__ import annotations

import numpy as np
import pytest

from bench.active_learning import Crops, LoopSize, labels_to_reach, next_labels, run_order
from bench.suite import OPTIONAL, SECTIONS, run_benchmarks
from model.net import build_net
from store.errors import ConfigError
from tests.annotator.labelled_db import TINY_NET


def test_the_uncertain_order_takes_the_scores_nearest_one_half_and_random_takes_any():
    scores = np.array([0.1, 0.52, 0.9, 0.45, 0.3, 0.5])
    free = np.array([0, 1, 2, 3, 4])  # 5 is labelled already
    rng = np.random.default_rng(0)
    assert sorted(next_labels("uncertain", scores, free, 2, rng).tolist()) == [1, 3]
    picked = next_labels("random", None, free, 3, np.random.default_rng(1))
    assert len(set(picked.tolist())) == 3 and set(picked.tolist()) <= set(free.tolist())


def test_the_mixed_order_draws_half_at_random_and_takes_the_most_uncertain_for_the_rest():
    scores = np.array([0.5, 0.49, 0.1, 0.2, 0.9, 0.05, 0.5])
    free = np.arange(6)  # 6 is labelled already
    picks = [next_labels("uncertain-mixed", scores, free, 4, np.random.default_rng(seed)) for seed in range(20)]
    for picked in picks:
        assert len(set(picked.tolist())) == 4 and set(picked.tolist()) <= set(free.tolist())
        left = np.setdiff1d(free, picked)  # the second half: the most uncertain of what the random half left
        assert np.abs(scores[picked[2:]] - 0.5).max() <= np.abs(scores[left] - 0.5).min()
    assert len({tuple(sorted(p.tolist())) for p in picks}) > 1, "the random half differs between seeds"
    with pytest.raises(ConfigError, match="unknown order"):
        next_labels("smallest", scores, free, 1, np.random.default_rng(0))


def test_labels_to_reach_is_the_first_round_at_the_target_or_none():
    labels = [0, 100, 200, 300]
    assert labels_to_reach(labels, np.array([0.2, 0.5, 0.7, 0.8]), 0.6) == 200
    assert labels_to_reach(labels, np.array([0.2, 0.3, 0.4, 0.5]), 0.6) is None


def test_a_bad_size_is_refused():
    with pytest.raises(ConfigError, match="step <= budget"):
        LoopSize(budget=10, step=20)


def test_active_learning_is_not_in_the_default_run_and_unknown_sections_are_named():
    assert "active-learning" in OPTIONAL and "active-learning" not in SECTIONS
    with pytest.raises(ConfigError, match=r"unknown section.*nope"):
        run_benchmarks(["nope"], quick=True)


def test_each_round_retrains_and_records_held_out_ap():
    rng = np.random.default_rng(0)
    n, s = 120, TINY_NET.crop_size
    label = (rng.random(n) < 0.3).astype(np.uint8)
    crops = (rng.normal(size=(n, 1, s, s)) + label[:, None, None, None]).astype(np.float16)
    pool = Crops(crops[:80], label[:80], np.repeat(["a", "b"], 40))
    held_out = Crops(crops[80:], label[80:], np.full(40, "c"))
    size = LoopSize(budget=50, step=20, epochs=1, seeds=1)
    parent = build_net(TINY_NET, seed=0)
    for order in ("uncertain", "random", "uncertain-mixed"):
        curve = run_order(order, 0, pool, held_out, size, parent)
        assert len(curve) == 4  # the parent, then after 20, 40 and 50 labels
        assert all(0.0 <= ap <= 1.0 for ap in curve)
