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
    code = binpick(["evaluate-sim", "--json", "--quiet", "--parts", "flange", "--heaps", "1", "--max-attempts", "2"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    row = result["per_part"]["flange"]
    assert set(row) >= {
        "six_dof", "four_dof", "attempts", "heaps", "wide", "six_dof_ci", "four_dof_ci", "discordant", "clearance",
        "ceiling_six_dof", "ceiling_four_dof", "vertical_fails_share", "baselines", "ceiling_six_dof_attempted",
        "six_dof_of_ceiling",
    }  # fmt: skip
    assert row["wide"] is True and 1 <= row["attempts"] <= 2
    assert 0.0 <= row["six_dof"] <= 1.0 and 0.0 <= row["four_dof"] <= 1.0
    assert set(row["baselines"]) == {"random", "topmost", "analytic"}


def test_a_pick_log_must_be_jsonl(tmp_path, capsys):
    args = ["evaluate-sim", "--quiet", "--parts", "tee", "--heaps", "1", "--pick-log", str(tmp_path / "x.txt")]
    assert binpick(args) == 2
    assert "expected a .jsonl file" in capsys.readouterr().err


def test_view_axis_lift_of_a_centre_dot_is_straight_down_the_camera_axis():
    import numpy as np

    from sim.evaluate import view_axis_lift
    from store.candidates import Candidates
    from tests.model.synthetic import camera

    cam = camera()
    P = np.array([[0.1, -0.05, 0.6]])
    contacts = P[:, None, :] + np.array([[[-0.01, 0.0, 0.0], [0.01, 0.0, 0.0]]])
    uv = cam.project(P)
    grasp = Candidates(
        ids=np.zeros(1, np.int64), contacts_uv=cam.project(contacts.reshape(-1, 3)).reshape(1, 2, 2).astype(np.float32),
        contacts_m=contacts.astype(np.float32), center_uv=uv.astype(np.float32), center_m=P.astype(np.float32),
        angle_rad=np.zeros(1, np.float32), width_m=np.full(1, 0.02, np.float32), width_px=np.ones(1, np.float32),
        finger_px=np.ones(1, np.float32), quality=np.ones(1, np.float32), scene_id="s",
    )  # fmt: skip
    np.testing.assert_allclose(view_axis_lift(uv, grasp, cam, 0.1), [[0.0, 0.0, -0.1]], atol=1e-6)
    off = view_axis_lift(uv + np.array([[0.0, 40.0]]), grasp, cam, 0.1)  # dot 40 px down the image: tilt towards +y
    assert off[0, 1] > 0 and abs(np.linalg.norm(off) - 0.1) < 1e-9 and abs(off[0, 0]) < 1e-9


def test_the_table_tells_the_shakes_and_what_the_4dof_arm_was_judged_on():
    from cli.evaluate_sim import table

    row = {"wide": True, "attempts": 10, "heaps": 2, "six_dof": 0.9, "four_dof": 0.5, "four_dof_attempts": 8,
           "discordant": {"six_only": 3, "four_only": 0},
           "clearance": {"parts_removed_share": 0.4, "picks_per_heap": 4.5, "shakes": 6, "shakes_per_pick": 0.667,
                         "shakes_with_four_free": 1}}  # fmt: skip
    text = "\n".join(table("flange", row))
    assert "shakes: 6 (0.667 per pick), 1 while the 4-DoF arm had a free candidate" in text
    assert "4-DoF judged on 8 attempts" in text
    assert "shakes" not in "\n".join(
        table("flange", {**row, "clearance": {"parts_removed_share": 0.4, "picks_per_heap": 4.5}})
    )


def test_the_table_holds_the_rate_against_the_ceiling_of_the_states_attempted():
    from cli.evaluate_sim import table

    row = {"wide": True, "attempts": 3, "heaps": 1, "six_dof": 0.3333, "four_dof": 0.0,
           "discordant": {"six_only": 1, "four_only": 0}, "ceiling_six_dof_attempted": 0.6667,
           "six_dof_of_ceiling": 0.5}  # fmt: skip
    assert "attempted on (67%): 50% of it" in "\n".join(table("channel", row))
    assert "attempted on" not in "\n".join(table("channel", {**row, "six_dof_of_ceiling": None}))


def test_the_table_gives_the_lead_with_its_paired_interval():
    from cli.evaluate_sim import table

    row = {"wide": True, "attempts": 3, "heaps": 1, "six_dof": 0.911, "four_dof": 0.826, "lead": 0.085,
           "lead_ci": [0.031, 0.142], "discordant": {"six_only": 1, "four_only": 0}}  # fmt: skip
    assert "6-DoF lead over 4-DoF: +8.5 points [+3.1, +14.2] (heaps, paired)" in "\n".join(table("flange", row))
    assert "lead" not in "\n".join(table("flange", {**row, "lead": None}))
    same = "\n".join(table("flange", {**row, "four_dof_same": 0.7, "lead_same": 0.211, "lead_same_ci": [0.1, 0.3]}))
    assert "4-DoF same      70%" in same and "lead over 4-DoF on the same grasp: +21.1 points [+10.0, +30.0]" in same


def test_a_part_without_any_attempt_still_gets_its_table():
    from cli.evaluate_sim import table

    rows = [{"kind": "state", "part": "channel", "heap": 0, "state": 0, "shaken": True, "four_free_left": 0},
            {"kind": "heap", "part": "channel", "heap": 0, "parts_initial": 20, "removed": 0, "stop": "blocked"}]  # fmt: skip
    out = summarise(rows, {"channel": True})["channel"]
    assert out["attempts"] == 0 and out["discordant"] == {"six_only": 0, "four_only": 0} and "lead" not in out
    assert "discordant: 6-DoF only 0, 4-DoF only 0" in "\n".join(table("channel", out))


def test_a_minimum_score_without_shaking_is_refused_in_one_line(capsys):
    assert binpick(["evaluate-sim", "--quiet", "--parts", "tee", "--heaps", "1", "--min-score", "0.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "min_score needs shake_when_blocked" in err and len(err.splitlines()) == 1


#: every flag of ``binpick evaluate-sim --help`` before the CLI parsed EvaluateConfig directly (1145273)
FLAGS = (
    "--check.clearance-m --check.grid-px --check.insertion-m --check.margin-m --check.max-hits --check.max-tilt-deg"
    " --check.max-turn-deg --check.palm-thickness-m --check.tip-clearance-m --check.turn-step-deg --collision-check"
    " --gripper --heaps --help --json --max-attempts --max-failures --max-shakes --min-score --model --no-ceilings"
    " --no-collision-check --no-json --no-no-ceilings --no-quiet --no-shake-when-blocked --no-turn-approach"
    " --no-vertical-fallback --parts --pick-log --quiet --rows --seed --shake-when-blocked --turn-approach"
    " --vertical-fallback --workers"
).split()


def test_the_flags_are_those_the_command_always_had(capsys):
    import re

    with pytest.raises(SystemExit):
        binpick(["evaluate-sim", "--help"])
    text = capsys.readouterr().out
    assert sorted(set(re.findall(r"(?<![\w-])--[a-z][a-z.-]*[a-z]", text))) == FLAGS


def test_the_flags_are_the_experiment_config_itself():
    import tyro

    from cli.evaluate_sim import EvaluateSimArgs
    from model.collision import CollisionCheckConfig

    args = tyro.cli(EvaluateSimArgs, args=[], prog="binpick evaluate-sim")
    assert args.experiment == EvaluateConfig() and not args.run.no_ceilings and args.run.rows is None
    argv = ["--parts", "flange", "channel", "--heaps", "3", "--seed", "500001", "--collision-check",
            "--shake-when-blocked", "--min-score", "0.5", "--check.max-hits", "2", "--no-ceilings", "--rows", "r.jsonl"]  # fmt: skip
    args = tyro.cli(EvaluateSimArgs, args=argv, prog="binpick evaluate-sim")
    assert args.experiment == EvaluateConfig(parts=("flange", "channel"), heaps=3, seed=500001, collision_check=True,
                                             shake_when_blocked=True, min_score=0.5,
                                             check=CollisionCheckConfig(max_hits=2))  # fmt: skip
    assert args.run.no_ceilings and str(args.run.rows) == "r.jsonl"
