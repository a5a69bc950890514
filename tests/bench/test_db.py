"""The store benchmark at a tiny size: what it built, and timings that are consistent (no thresholds)."""

from __future__ import annotations

import math

from bench import db as bench


def test_bench_reports_the_store_section(monkeypatch):
    monkeypatch.setattr(bench, "N_SCENES", 3)
    monkeypatch.setattr(bench, "PER_SCENE", 40)
    monkeypatch.setattr(bench, "N_ANA", 60)
    monkeypatch.setattr(bench, "N_BEN", 20)
    result = bench.run(quick=True)["store"]
    assert result["candidates"] == 120 and result["label_events"] == 80
    assert result["durability"] == "journal_mode=wal, synchronous=FULL"
    timings = [k for k in result if k.endswith(("_ms", "_s"))]
    assert {"label_write_ms", "queue_50_ms", "import_24k_s", "label_write_p95_ms", "disk_fsync_ms"} <= set(timings)
    for key in timings:  # every timing is a measured duration, not a placeholder
        assert isinstance(result[key], float) and math.isfinite(result[key]) and result[key] >= 0, key
    assert result["label_write_p95_ms"] >= result["label_write_ms"]  # the 95th percentile is not below the median
    assert result["import_24k_s"] > 0
