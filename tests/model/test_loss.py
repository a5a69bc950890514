"""Focal loss: its definition, the stage-2 scaling and one-positive maps."""

from __future__ import annotations

import math

import pytest
import torch

from model.loss import FocalLossConfig, focal_loss, heatmap_loss, one_hot_maps, quality_loss
from store.errors import ConfigError


def test_matches_the_formula():
    logits = torch.tensor([2.0, -1.0, 0.5, -3.0])
    targets = torch.tensor([1.0, 1.0, 0.0, 0.0])
    p = torch.sigmoid(logits)
    p_t = torch.where(targets == 1, p, 1 - p)
    alpha_t = torch.where(targets == 1, torch.tensor(0.75), torch.tensor(0.25))
    expected = -alpha_t * (1 - p_t) ** 2 * torch.log(p_t)
    torch.testing.assert_close(focal_loss(logits, targets), expected)


def test_gamma_zero_alpha_half_is_half_the_cross_entropy():
    logits = torch.randn(50)
    targets = (torch.rand(50) > 0.5).float()
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    torch.testing.assert_close(focal_loss(logits, targets, alpha=0.5, gamma=0.0), 0.5 * bce)


def test_easy_examples_are_down_weighted():
    easy = focal_loss(torch.tensor([4.0]), torch.tensor([1.0]))
    hard = focal_loss(torch.tensor([-4.0]), torch.tensor([1.0]))
    bce_ratio = math.log1p(math.exp(4.0)) / math.log1p(math.exp(-4.0))
    assert hard / easy > 100 * bce_ratio


def test_stable_for_very_negative_logits():
    value = focal_loss(torch.tensor([-80.0, 80.0]), torch.tensor([1.0, 0.0]))
    assert torch.isfinite(value).all()
    assert (value > 0).all()


def test_one_hot_maps_put_one_pixel_at_col_row():
    maps = one_hot_maps(torch.tensor([[3, 1], [0, 4]]), 5)
    assert maps.sum().item() == 2
    assert maps[0, 1, 3] == 1 and maps[1, 4, 0] == 1


def test_heatmap_loss_is_scaled_and_lowest_at_the_target():
    target = torch.tensor([[2, 3]])
    hit = torch.full((1, 6, 6), -8.0)
    hit[0, 3, 2] = 8.0
    miss = torch.full((1, 6, 6), -8.0)
    miss[0, 0, 0] = 8.0
    cfg = FocalLossConfig(scale=1000.0)
    assert heatmap_loss(hit, target, cfg) < heatmap_loss(miss, target, cfg)
    unscaled = heatmap_loss(miss, target, FocalLossConfig(scale=1.0))
    torch.testing.assert_close(heatmap_loss(miss, target, cfg), 1000 * unscaled)


def test_quality_loss_is_the_mean():
    logits, labels = torch.tensor([1.0, -2.0]), torch.tensor([1.0, 0.0])
    torch.testing.assert_close(quality_loss(logits, labels, FocalLossConfig()), focal_loss(logits, labels).mean())


@pytest.mark.parametrize(
    ("kwargs", "word"), [({"alpha": 1.5}, "alpha"), ({"gamma": -1}, "gamma"), ({"scale": 0}, "scale")]
)
def test_bad_config_names_the_field(kwargs, word):
    with pytest.raises(ConfigError, match=word):
        FocalLossConfig(**kwargs)


def test_penalty_reduced_loss_forgives_near_misses_more_than_far_ones():
    target = torch.tensor([[8, 8]])
    near = torch.full((1, 16, 16), -8.0)
    near[0, 8, 9] = 4.0  # one pixel off
    far = torch.full((1, 16, 16), -8.0)
    far[0, 1, 1] = 4.0
    cfg = FocalLossConfig(scale=1000.0)
    plain_near, plain_far = heatmap_loss(near, target, cfg), heatmap_loss(far, target, cfg)
    torch.testing.assert_close(plain_near, plain_far, rtol=1e-4, atol=1e-6)  # plain focal: a miss is a miss
    assert heatmap_loss(near, target, cfg, sigma_px=2.0) < heatmap_loss(far, target, cfg, sigma_px=2.0)
    hit = torch.full((1, 16, 16), -8.0)
    hit[0, 8, 8] = 4.0
    torch.testing.assert_close(
        heatmap_loss(hit, target, cfg, sigma_px=2.0) < heatmap_loss(near, target, cfg, sigma_px=2.0), torch.tensor(True)
    )
