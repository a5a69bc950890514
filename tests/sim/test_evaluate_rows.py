"""sim.evaluate.rows: the typed rows read every committed rows file and write it back unchanged,
the rows a heap run writes are those records, and the schema page names every field."""

from __future__ import annotations

import dataclasses
import json

import pytest

from sim.evaluate.rows import (
    RECORDS,
    AttemptRow,
    ConfigRow,
    HeapRow,
    StateRow,
    parse_row,
    read_records,
    schema_markdown,
)
from store.errors import ConfigError
from tests.sim.conftest import ROOT

ROWS_FILE = ROOT / "results" / "default" / "evaluate_sim_seed500001_min_score_rows.jsonl"


def _lines(path):
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def test_a_committed_rows_file_reads_into_records_and_back_line_for_line():
    lines = _lines(ROWS_FILE)
    records = [parse_row(obj) for obj in lines]
    assert [r.to_dict() for r in records] == lines
    # (files written before 1145273 put approach_v before center_m: equal objects, another key order)
    kinds = {type(r) for r in records}
    assert kinds == {ConfigRow, StateRow, AttemptRow, HeapRow} and isinstance(records[0], ConfigRow)
    assert read_records(ROWS_FILE) == records


def test_every_committed_rows_file_of_every_version_round_trips():
    paths = sorted((ROOT / "results").glob("*/*_rows.jsonl"))
    assert len(paths) >= 8  # the default model's six and v1 / v2's
    for path in paths:
        for number, obj in enumerate(_lines(path), start=1):
            assert parse_row(obj).to_dict() == obj, f"{path.name}:{number}"


def test_optional_fields_are_left_out_where_none_and_nullable_ones_kept():
    row = AttemptRow(part="tee", heap=0, state=0, attempt=0, candidate="00000000000000aa", score=0.5, width_m=0.02,
                     approach_v=[0.0, 0.0, -0.1], tilt_deg=0.0, six_dof=True, four_dof=None, reason_six="feasible",
                     reason_four="blocked", random=None, reason_random="no_candidate", topmost=False,
                     reason_topmost="collision", analytic=True, reason_analytic="feasible")  # fmt: skip
    d = row.to_dict()
    assert d["kind"] == "attempt" and d["four_dof"] is None and d["random"] is None
    assert "center_m" not in d and "candidate_four" not in d and "chosen_feasible" not in d
    assert AttemptRow.from_dict(d) == row


def test_a_row_with_unknown_or_missing_keys_is_refused():
    state = {"kind": "state", "part": "tee", "heap": 0, "state": 0, "parts_in_bin": 3, "candidates": 10}
    assert parse_row(state) == StateRow(part="tee", heap=0, state=0, parts_in_bin=3, candidates=10)
    with pytest.raises(ConfigError, match="unknown keys colour"):
        parse_row({**state, "colour": "red"})
    with pytest.raises(ConfigError, match="missing keys candidates"):
        parse_row({k: v for k, v in state.items() if k != "candidates"})
    with pytest.raises(ConfigError, match="not an evaluate-sim row"):
        parse_row({"kind": "scene"})


def test_the_schema_page_has_a_table_per_kind_naming_every_field_with_its_meaning():
    page = schema_markdown()
    for kind, record in RECORDS.items():
        assert f"## `{kind}`" in page
        table = page.split(f"## `{kind}`")[1].split("\n## ")[0]
        assert f'| `kind` | string | `"{kind}"` |' in table
        for f in dataclasses.fields(record):
            line = next(line for line in table.splitlines() if line.startswith(f"| `{f.name}` |"))
            _key, kind_of, meaning = (cell.strip() for cell in line.strip("|").split(" | "))
            assert kind_of and len(meaning) > 3, line
    assert "| `four_dof` | boolean or null |" in page and "| `shakes` | integer, optional |" in page


def test_the_config_row_holds_every_run_key_of_the_config_in_its_order():
    from model.collision import CollisionCheckConfig
    from sim.evaluate.config import EvaluateConfig

    for config in (EvaluateConfig(), EvaluateConfig(collision_check=True, turn_approach=True, vertical_fallback=True,
                                                    shake_when_blocked=True, min_score=0.5,
                                                    check=CollisionCheckConfig(max_hits=1))):  # fmt: skip
        header = {"kind": "config", **config.run_key(), "model": "model/default", "gripper": "g"}
        assert list(ConfigRow.from_dict(header).to_dict().items()) == list(header.items())


def test_a_heap_run_writes_its_rows_through_the_records():
    from tests.sim.test_evaluate import _fake_run

    run, _, _ = _fake_run({(0, 2): True, (1, 0): True})
    rows = run.run()
    assert {r["kind"] for r in rows} == {"state", "attempt", "heap"}
    assert [list(parse_row(r).to_dict().items()) for r in rows] == [list(r.items()) for r in rows]
