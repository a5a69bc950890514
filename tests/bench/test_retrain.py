"""The retrain / report / export bench section runs and reports every key (quick mode)."""

from __future__ import annotations

import pytest

from bench.retrain import run


@pytest.mark.slow
def test_quick_bench_reports_every_number():
    got = run(quick=True)["retrain"]
    keys = {
        "retrain_s_per_1000_labels",
        "train_epoch_s_per_1000_labels",
        "score_all_s",
        "report_s_per_1000_labels",
        "export_npz_s_per_1000_labels",
        "export_cornell_s_per_1000_labels",
    }
    assert keys <= set(got)
    assert all(got[k] > 0 for k in keys)
    assert got["labels"] == got["report_candidates"] == 300
