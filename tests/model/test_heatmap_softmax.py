"""Stage 2's softmax loss against a sub-pixel target and the median decode: the target map's mean
is the target (no half-pixel pull at an even crop's centre), the median reads one peak as its
place and a split map as the side with more mass, a model trained this way stores its decode."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from model.approach import MEDIAN, PEAK, ApproachConfig, decode_dots, heatmap_medians, heatmap_probabilities
from model.loss import heatmap_softmax_loss, target_distributions
from model.metrics import approach_metrics
from store.errors import ConfigError

S = 48


@settings(max_examples=60, deadline=None)
@given(u=st.floats(6.0, S - 7.0), v=st.floats(6.0, S - 7.0), sigma=st.sampled_from([0.0, 0.7, 1.0, 1.5]))
def test_target_map_sums_to_one_and_its_mean_is_the_subpixel_target(u, v, sigma):
    maps = target_distributions(torch.tensor([[u, v]]), S, sigma)[0].double().numpy()
    assert maps.sum() == pytest.approx(1.0, abs=1e-5)
    axis = np.arange(S)
    mean = (maps.sum(0) * axis).sum(), (maps.sum(1) * axis).sum()
    assert mean == pytest.approx((u, v), abs=2e-3)


def test_the_centre_of_an_even_crop_is_split_over_its_four_pixels():
    maps = target_distributions(torch.tensor([[23.5, 23.5]]), S, 0.0)[0].numpy()
    assert np.flatnonzero(maps.ravel() > 0).size == 4
    assert maps[23:25, 23:25] == pytest.approx(np.full((2, 2), 0.25))


@settings(max_examples=60, deadline=None)
@given(u=st.floats(3.0, S - 4.0), v=st.floats(3.0, S - 4.0), sigma=st.sampled_from([0.0, 1.0]))
def test_median_of_the_target_map_gives_the_target_back(u, v, sigma):
    maps = target_distributions(torch.tensor([[u, v]]), S, sigma).numpy()
    assert heatmap_medians(maps)[0] == pytest.approx((u, v), abs=0.1)  # exact at a pixel or between two


def test_median_takes_the_side_with_more_than_half_the_mass():
    maps = np.zeros((2, S, S))
    maps[0, 30, 23] = 0.6  # 60 % of the mass 6 rows below the centre row, 40 % 6 above
    maps[0, 18, 24] = 0.4
    maps[1, 24, 10] = 1.0
    dots = heatmap_medians(maps)
    assert dots[0, 1] == pytest.approx(30.0, abs=0.5) and dots[1] == pytest.approx((10.0, 24.0), abs=0.5)


def test_softmax_loss_is_lowest_for_a_map_peaked_on_the_target():
    target = torch.tensor([[23.5, 30.2]])
    on = torch.log(target_distributions(target, S, 1.0) + 1e-9)
    off = torch.log(target_distributions(torch.tensor([[23.5, 18.0]]), S, 1.0) + 1e-9)
    assert heatmap_softmax_loss(on, target, 1.0) < heatmap_softmax_loss(off, target, 1.0)
    flat = torch.zeros(1, S, S)
    assert heatmap_softmax_loss(flat, target, 1.0) == pytest.approx(np.log(S * S), rel=1e-5)


def test_probabilities_follow_the_decode():
    logits = np.random.default_rng(0).normal(size=(3, S, S))
    soft = heatmap_probabilities(logits, MEDIAN)
    assert soft.reshape(3, -1).sum(1) == pytest.approx(np.ones(3), abs=1e-5)
    assert heatmap_probabilities(logits, PEAK) == pytest.approx(1 / (1 + np.exp(-logits)), abs=1e-6)
    with pytest.raises(ValueError, match="decode"):
        decode_dots(soft, "mean")
    assert heatmap_probabilities(np.zeros((0, S, S)), MEDIAN).shape == (0, S, S)
    assert decode_dots(heatmap_probabilities(np.zeros((0, S, S)), MEDIAN), MEDIAN).shape == (0, 2)


def test_metrics_read_the_maps_as_the_model_does():
    """A centre label (23.5, 23.5) and a map with the four centre pixels equal: both decodes read
    the centre itself (validation used to take the integer argmax, 0.71 px off)."""
    logits = np.full((1, S, S), -20.0)
    logits[0, 23:25, 23:25] = 5.0
    target = np.array([[23.5, 23.5]])
    mpp, L = 1 / 254.0, 0.1
    peak = approach_metrics(logits, target, mpp, L, PEAK)
    median = approach_metrics(logits, target, mpp, L, MEDIAN)
    assert median["peak_error_px_mean"] == pytest.approx(0.0, abs=1e-6)
    assert median["angle_error_deg_mean"] == pytest.approx(0.0, abs=1e-4)
    assert peak["peak_error_px_mean"] == pytest.approx(0.0, abs=1e-6)


def test_decode_is_stored_with_the_approach_and_peak_keeps_the_old_json():
    config = ApproachConfig.for_crop(48, 0.1)
    assert "decode" not in config.to_dict()
    median = ApproachConfig.from_dict({**config.to_dict(), "decode": "median"})
    assert median.decode == MEDIAN and ApproachConfig.from_dict(median.to_dict()) == median
    with pytest.raises(ConfigError, match="decode must be one of peak, median"):
        ApproachConfig.from_dict({**config.to_dict(), "decode": "mean"})
