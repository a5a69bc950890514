"""The network's shapes, configuration checks and the parts each output depends on."""

from __future__ import annotations

import pytest
import torch

from model.net import NetConfig, build_net, count_flops
from store.errors import ConfigError

SMALL = NetConfig(crop_size=24, widths=(2, 4, 6, 8), dense=(16, 8))


def test_outputs_have_the_crop_size():
    net = build_net(SMALL, seed=0).eval()
    quality, heatmap = net(torch.zeros(5, 1, 24, 24))
    assert quality.shape == (5,)
    assert heatmap.shape == (5, 24, 24)


def test_quality_and_heatmap_agree_with_forward():
    net = build_net(SMALL, seed=0).eval()
    x = torch.randn(3, 1, 24, 24)
    with torch.no_grad():
        q, h = net(x)
        assert torch.equal(net.quality(x), q)
        assert torch.equal(net.heatmap(x), h)


def test_heatmap_starts_at_the_one_pixel_prior():
    net = build_net(SMALL, seed=0).eval()
    with torch.no_grad():
        p = torch.sigmoid(net.heatmap(torch.randn(2, 1, 24, 24)))
    assert torch.allclose(p, torch.full_like(p, 1 / 24**2), rtol=0.02)


def test_quality_is_max_pooled_so_a_larger_crop_still_scores():
    net = build_net(SMALL, seed=0).eval()
    with torch.no_grad():
        assert net.quality(torch.randn(2, 1, 48, 48)).shape == (2,)


def test_stage_two_gradients_do_not_reach_the_quality_head():
    net = build_net(SMALL, seed=0)
    net.heatmap(torch.randn(2, 1, 24, 24)).sum().backward()
    assert all(p.grad is None for p in net.quality_head.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.pose_decoder.parameters())


def test_same_seed_same_weights_and_other_seed_differs():
    a, b, c = build_net(SMALL, seed=3), build_net(SMALL, seed=3), build_net(SMALL, seed=4)
    wa, wb, wc = (n.extractor.stem[0].weight for n in (a, b, c))
    assert torch.equal(wa, wb)
    assert not torch.equal(wa, wc)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"crop_size": 30}, "crop_size"),
        ({"crop_size": 8}, "crop_size"),
        ({"widths": (8, 16, 32)}, "widths"),
        ({"widths": (8, 16, 0, 32)}, "widths"),
        ({"dense": (512,)}, "dense"),
    ],
)
def test_bad_config_names_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        NetConfig(**kwargs)


def test_config_dict_round_trip():
    assert NetConfig.from_dict(SMALL.to_dict()) == SMALL


def test_unknown_config_field_is_refused():
    with pytest.raises(ConfigError, match="colour"):
        NetConfig.from_dict({**SMALL.to_dict(), "colour": 1})


def test_flops_grow_with_width_and_the_decoder_costs_more():
    wide = NetConfig(crop_size=24, widths=(4, 8, 12, 16), dense=(16, 8))
    assert count_flops(wide) > 2 * count_flops(SMALL)
    assert count_flops(SMALL, "heatmap") > count_flops(SMALL, "quality")
