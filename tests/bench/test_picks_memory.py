"""``binpick bench --only picks-memory``: the logs it writes and what it reports (no timing asserted)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import picks_memory
from store.picklog import read_pick_log


def test_the_sample_log_repeated_gives_every_line_its_own_import_key(tmp_path):
    log = tmp_path / "picks.jsonl"
    picks_memory.write_sample_log(log, 20)
    records = read_pick_log(log)
    assert len(records) == 20 and len({(r.attempt, r.cycle) for r in records}) == 20
    assert all(Path(r.scene).is_absolute() and Path(r.scene).is_file() for r in records)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_quick_run_imports_every_line_and_refuses_a_fifo_and_a_device(monkeypatch):
    monkeypatch.setattr(picks_memory, "REFUSAL_TIMEOUT_S", 60.0)
    result = picks_memory.run(quick=True)["picks-memory"]
    assert result["lines_20k_imported"] == 20_000
    assert result["floor_8_lines_mb"] > 0 and result["lines_20k_mb"] > 0
    assert (result["fifo_exit"], result["device_exit"]) == (2, 2)
    json.dumps(result)
