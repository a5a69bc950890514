"""``binpick evaluate-sim``: the per-part summary, and one real (small) run of the experiment."""

from __future__ import annotations

import json

import pytest

from cli.main import main as binpick
from sim.evaluate import EvaluateConfig, summarise
from store.errors import ConfigError


def test_summary_rates_per_part():
    rows = [
        {
            "part": "flange",
            "heap": 0,
            "attempt": 0,
            "six_dof": True,
            "four_dof": False,
            "reason_six": "feasible",
            "reason_four": "collision",
            "tilt_deg": 20.0,
        },
        {
            "part": "flange",
            "heap": 0,
            "attempt": 1,
            "six_dof": False,
            "four_dof": False,
            "reason_six": "no_touch",
            "reason_four": "no_touch",
            "tilt_deg": 10.0,
        },
        {
            "part": "tee",
            "heap": 3,
            "attempt": 0,
            "six_dof": True,
            "four_dof": True,
            "reason_six": "feasible",
            "reason_four": "feasible",
            "tilt_deg": 5.0,
        },
    ]
    out = summarise(rows, {"flange": True, "tee": False})
    assert out["flange"]["six_dof"] == 0.5 and out["flange"]["four_dof"] == 0.0
    assert out["flange"]["attempts"] == 2 and out["flange"]["heaps"] == 1 and out["flange"]["wide"] is True
    assert out["flange"]["outcomes_four_dof"] == {"collision": 1, "no_touch": 1}
    assert out["tee"] == {**out["tee"], "six_dof": 1.0, "four_dof": 1.0, "attempts": 1, "wide": False}


def test_bad_config_is_refused():
    with pytest.raises(ConfigError, match="heaps"):
        EvaluateConfig(heaps=0)


@pytest.mark.slow
def test_one_heap_of_one_part_gives_the_promised_json(capsys):
    code = binpick(["evaluate-sim", "--json", "--quiet", "--parts", "flange", "--heaps", "1", "--attempts", "2"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    row = result["per_part"]["flange"]
    assert set(row) >= {"six_dof", "four_dof", "attempts", "wide"}
    assert row["wide"] is True and 1 <= row["attempts"] <= 2
    assert 0.0 <= row["six_dof"] <= 1.0 and 0.0 <= row["four_dof"] <= 1.0
