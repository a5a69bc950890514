"""The CNN benchmark section reports every key ``binpick bench`` promises (values not judged)."""

from __future__ import annotations

import pytest

from bench.cnn import matmul_gflops, run


def test_matmul_rate_is_measured():
    assert matmul_gflops(n=256, repeats=2) > 0


@pytest.mark.slow
def test_quick_run_has_every_key():
    result = run(quick=True)
    for key in ("score_crops_per_s", "flop_fraction", "pipeline_200_ms", "train_crops_per_s"):
        assert isinstance(result[key], float) and result[key] > 0, key
    # a ratio of two timings on a shared CPU: finite and positive, not bounded (no timing thresholds)
    assert 0 < result["flop_fraction"] < float("inf")
