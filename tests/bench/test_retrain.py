"""The retrain / report / export bench section (quick mode): what it ran on and consistent timings."""

from __future__ import annotations

import math

import pytest

from bench.retrain import run


@pytest.mark.slow
def test_quick_bench_reports_every_number():
    got = run(quick=True)["retrain"]
    per_1000 = {
        "retrain_s_per_1000_labels",
        "train_epoch_s_per_1000_labels",
        "crops_s_per_1000_labels",
        "report_s_per_1000_labels",
        "export_npz_s_per_1000_labels",
        "export_cornell_s_per_1000_labels",
    }
    assert per_1000 | {"score_all_s"} <= set(got)
    for key in per_1000 | {"score_all_s"}:
        assert isinstance(got[key], float) and math.isfinite(got[key]) and got[key] >= 0, key
    assert got["retrain_s_per_1000_labels"] > 0
    # cutting the crops is one part of the whole retrain
    assert got["crops_s_per_1000_labels"] <= got["retrain_s_per_1000_labels"]
    assert got["labels"] == got["report_candidates"] == 300 and got["epochs"] == 1
    assert got["candidates"] >= got["labels"] and got["crop_px"] == 48
