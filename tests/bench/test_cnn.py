"""The CNN benchmark section: its rate formulas and every key ``binpick bench`` promises (no timing thresholds)."""

from __future__ import annotations

import math

import pytest

from bench import cnn
from bench.cnn import matmul_gflops, run
from model.net import count_flops


def test_matmul_rate_is_two_n_cubed_flops_over_the_median_time(monkeypatch):
    monkeypatch.setattr(cnn, "median_time", lambda fn, repeats: (fn(), 0.5)[1])
    assert matmul_gflops(n=64, repeats=2) == pytest.approx(2 * 64**3 / 0.5 / 1e9)


def test_the_measured_matmul_rate_is_a_finite_rate():
    gflops = matmul_gflops(n=256, repeats=2)
    assert math.isfinite(gflops) and 1e-3 < gflops < 1e6  # GFLOP/s of any CPU or GPU


@pytest.mark.slow
def test_quick_run_has_every_key_and_consistent_derived_numbers():
    result = run(quick=True)
    for key in ("score_crops_per_s", "heatmap_crops_per_s", "matmul_gflops", "pipeline_200_ms", "train_crops_per_s"):
        assert isinstance(result[key], float) and math.isfinite(result[key]) and result[key] > 0, key
    from model.net import NetConfig

    config = NetConfig.from_dict(result["cnn_net"])
    assert result["score_mflop_per_crop"] == round(count_flops(config, "quality") / 1e6, 2)
    expected = result["score_mflop_per_crop"] * 1e6 * result["score_crops_per_s"] / (result["matmul_gflops"] * 1e9)
    assert result["flop_fraction"] == pytest.approx(expected, rel=0.02)  # from the rounded numbers
    scene, candidates = result["pipeline_200_scene"].rsplit(", ", 1)
    assert scene and 0 < int(candidates.split()[0]) <= 200  # the first sample scene, capped at 200 candidates
    assert result["cnn_threads"] >= 1
