"""The ``load`` bench section on the real capture: both medians measured (no timing thresholds here)."""

from __future__ import annotations

import math

import pytest

from bench import load as bench
from tests.conftest import ENSENSO_ZIP, require_real


@pytest.mark.real_data
def test_load_bench_reports_both_medians_in_milliseconds():
    require_real(ENSENSO_ZIP)
    assert bench.find_real_ensenso_zip().exists()
    results = bench.run(quick=True)
    assert "load_ensenso_note" not in results  # the real capture was timed, not the synthetic stand-in
    keys = ("load_ensenso_ms", "load_ensenso_cold_ms", "load_tiff_ms", "load_tiff_zlib_ms")
    for key in keys:
        assert isinstance(results[key], float) and math.isfinite(results[key]) and results[key] > 0, key
    assert set(results) == set(keys)


@pytest.mark.real_data
def test_matcher_bench_reports_the_before_and_default_settings():
    from bench import matcher as bench_matcher

    require_real(ENSENSO_ZIP)
    results = bench_matcher.run(quick=True)["matcher"]
    assert len(results) == 2
    for row in results.values():
        assert set(row) == {"valid", "bleed", "columns", "right_bin", "left_bin", "plate_rms_mm", "outliers", "ms"}
    assert "| setting |" in bench_matcher.markdown(results)
