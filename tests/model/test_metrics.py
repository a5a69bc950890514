"""Stage-1 and stage-2 metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.approach import heatmap_peaks
from model.metrics import (
    accuracy,
    angle_between_deg,
    approach_metrics,
    average_precision,
    crop_plane_approach,
    expected_calibration_error,
    roc_auc,
)


def test_average_precision_by_hand():
    # ranking: +, -, +, -  -> precision at the positives 1/1 and 2/3
    scores = np.array([0.9, 0.8, 0.7, 0.1])
    labels = np.array([1, 0, 1, 0])
    assert math.isclose(average_precision(scores, labels), (1.0 + 2 / 3) / 2)


def test_roc_auc_by_hand_and_with_ties():
    assert math.isclose(roc_auc(np.array([0.9, 0.8, 0.7, 0.1]), np.array([1, 0, 1, 0])), 0.75)
    assert math.isclose(roc_auc(np.array([0.5, 0.5]), np.array([1, 0])), 0.5)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1), st.booleans()), min_size=2, max_size=40))
def test_roc_auc_equals_pairwise_count(pairs):
    s = np.array([p[0] for p in pairs])
    y = np.array([int(p[1]) for p in pairs])
    if y.min() == y.max():
        assert math.isnan(roc_auc(s, y))
        return
    pos, neg = s[y == 1], s[y == 0]
    expected = (np.sum(pos[:, None] > neg[None]) + 0.5 * np.sum(pos[:, None] == neg[None])) / (len(pos) * len(neg))
    assert math.isclose(roc_auc(s, y), expected, abs_tol=1e-12)


def test_perfect_ranking_has_ap_and_auc_one():
    s = np.linspace(0, 1, 20)
    y = (s > 0.6).astype(int)
    assert average_precision(s, y) == 1.0
    assert roc_auc(s, y) == 1.0


def test_accuracy_and_calibration():
    p = np.array([0.9, 0.9, 0.1, 0.1])
    y = np.array([1, 0, 0, 0])
    assert accuracy(p, y) == 0.75
    # bin 9: mean p 0.9, mean y 0.5 -> 0.4; bin 1: 0.1 vs 0 -> 0.1; each half the data
    assert math.isclose(expected_calibration_error(p, y), 0.25)
    assert expected_calibration_error(np.array([0.0, 1.0]), np.array([0, 1])) == 0.0


def test_heatmap_peaks_are_col_row():
    maps = np.zeros((2, 5, 7))
    maps[0, 1, 6] = 1
    maps[1, 4, 0] = 1
    assert heatmap_peaks(maps, refine=False).tolist() == [[6, 1], [0, 4]]


def test_dot_at_centre_lifts_straight_at_the_camera_and_is_unit():
    v = crop_plane_approach(np.array([[31.5, 31.5], [31.5, 40.0]]), 64, 0.001, 0.1)
    np.testing.assert_allclose(v[0], [0, 0, -1])
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
    assert v[1, 1] > 0 and v[1, 0] == 0


def test_angle_error_of_a_known_tilt():
    # a dot 50 mm off the centre with L = 100 mm is a 30 degree tilt
    maps = np.zeros((1, 64, 64))
    maps[0, 32 + 0, 32] = 1  # peak at the (rounded) centre column/row 32
    target = np.array([[32, 32 + 50]])
    m = approach_metrics(maps, target, metres_per_px=0.001, length_m=0.1)
    assert math.isclose(m["peak_error_px_mean"], 50.0)
    assert abs(m["angle_error_deg_mean"] - 30.0) < 1.0


def test_angle_between():
    a = np.array([[1.0, 0, 0]])
    assert math.isclose(angle_between_deg(a, np.array([[0, 2.0, 0]]))[0], 90.0)


def test_the_centre_baseline_is_the_crop_centre_between_the_middle_pixels():
    s = 48
    maps = np.zeros((2, s, s), np.float32)
    maps[:, 0, 0] = 1.0
    centre = (s - 1) / 2  # 23.5: pixel centres run 0..47
    m = approach_metrics(maps, np.array([[centre, centre], [centre + 3.0, centre - 4.0]]), 0.0025, 0.1)
    assert m["centre_baseline_peak_error_px_mean"] == pytest.approx(2.5)  # (0 + 5) / 2
    assert m["centre_baseline_angle_error_deg_mean"] > 0
    at_centre = approach_metrics(maps[:1], np.array([[centre, centre]]), 0.0025, 0.1)
    assert at_centre["centre_baseline_peak_error_px_mean"] == 0.0
    assert at_centre["centre_baseline_angle_error_deg_mean"] == pytest.approx(0.0, abs=1e-6)
