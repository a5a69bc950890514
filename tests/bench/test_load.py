"""The ``load`` bench section runs and reports its keys (no timing thresholds here)."""

from __future__ import annotations

import pytest

from bench import load as bench
from tests.conftest import ENSENSO_ZIP, require_real


@pytest.mark.real_data
def test_load_bench_reports_both_medians_in_milliseconds():
    require_real(ENSENSO_ZIP)
    results = bench.run(quick=True)
    assert results["load_ensenso_ms"] > 0 and results["load_tiff_ms"] > 0
    assert results["load_ensenso_cold_ms"] > 0


@pytest.mark.real_data
def test_matcher_bench_reports_the_before_and_default_settings():
    from bench import matcher as bench_matcher

    require_real(ENSENSO_ZIP)
    results = bench_matcher.run(quick=True)["matcher"]
    assert len(results) == 2
    for row in results.values():
        assert set(row) == {"valid", "bleed", "columns", "right_bin", "left_bin", "plate_rms_mm", "outliers", "ms"}
    assert "| setting |" in bench_matcher.markdown(results)
