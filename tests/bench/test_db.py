"""The store benchmark runs and reports its keys (at a tiny size; no timing thresholds)."""

from __future__ import annotations

from bench import db as bench


def test_bench_reports_the_store_section(monkeypatch):
    monkeypatch.setattr(bench, "N_SCENES", 3)
    monkeypatch.setattr(bench, "PER_SCENE", 40)
    monkeypatch.setattr(bench, "N_ANA", 60)
    monkeypatch.setattr(bench, "N_BEN", 20)
    result = bench.run(quick=True)["store"]
    assert {"label_write_ms", "queue_50_ms", "import_24k_s"} <= set(result)
    assert all(result[k] > 0 for k in ("label_write_ms", "queue_50_ms", "import_24k_s"))
    assert result["candidates"] == 120 and result["label_events"] == 80
    assert result["durability"] == "journal_mode=wal, synchronous=FULL"
