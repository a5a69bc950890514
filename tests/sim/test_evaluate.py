"""sim.evaluate: emptying a heap (the 6-DoF arm drives it, every arm sees the same states), the
bootstrap interval, the summary, and one real emptied heap whose pick log the validator accepts."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.sampling import candidates_from_contacts
from sim.evaluate import (
    ARMS,
    EvaluateConfig,
    HeapRun,
    StateRow,
    bootstrap_ci,
    bootstrap_lead_ci,
    cached_model,
    evaluate,
    pick_records,
    summarise,
)
from store.picklog import read_pick_log
from tests.model.synthetic import camera

SIX_V = np.array([0.0, 0.01, -0.0995])  # the fake model's approach vector


class _Labeller:
    def __init__(self, state: int) -> None:
        self.state = state


def _candidates(n: int):
    x = np.linspace(-0.05, 0.05, n)
    contacts = np.stack([np.stack([x - 0.01, 0 * x, 0.6 + x / 10], 1), np.stack([x + 0.01, 0 * x, 0.6 + x / 10], 1)], 1)
    return candidates_from_contacts(contacts, camera(), "s", 0.012)


def _fake_run(outcomes: dict[tuple[int, int], bool], parts: int = 3, candidates: int = 4, four_order=None):
    """A HeapRun without physics or rendering: ``outcomes[(state, candidate)]`` is the 6-DoF verdict
    (default False); every judge call is recorded with the state it was made on; ``four_order``:
    the 4-DoF arm's order when a collision check set it apart (default: the model's)."""
    run = HeapRun.__new__(HeapRun)
    run.part_name, run.heap_index = "tee", 0
    run.config = EvaluateConfig(parts=("tee",), max_failures=3)
    run.gripper = type("G", (), {"approach_length_m": 0.1})()
    run.T_world_object = np.tile(np.eye(4), (parts, 1, 1))
    run.T_world_object[:, 0, 3] = np.arange(parts)  # instance i sits at x = i
    run.baseline_rng = np.random.default_rng(0)
    run.timings = {"settle_s": 0.0, "render_s": 0.0, "state_s": 0.0, "ceiling_s": 0.0, "judge_s": 0.0}
    calls: list[tuple[int, int, str]] = []
    resettled: list[int] = []
    scores = np.linspace(0.9, 0.1, candidates).astype(np.float32)  # the model ranks candidate 0 first

    def state(k):
        return {"row": StateRow(part="tee", heap=0, state=k, parts_in_bin=len(run.T_world_object), candidates=candidates),
                "labeller": _Labeller(k), "candidates": _candidates(candidates), "scores": scores, "crops": None,
                "six_order": np.arange(candidates), "approach_v": None,
                "four_order": np.arange(candidates) if four_order is None else np.asarray(four_order)}  # fmt: skip

    def judge(labeller, cands, index, v):
        kind = "six" if np.allclose(v, SIX_V) else "four" if np.allclose(v, [0, 0, -0.1]) else "baseline"
        calls.append((labeller.state, index, kind))
        ok = outcomes.get((labeller.state, index), False) and kind == "six"  # baselines always fail here
        return ok, "feasible" if ok else "collision", 0 if ok else -1

    def resettle(picked):
        resettled.append(float(run.T_world_object[picked, 0, 3]))
        run.T_world_object = np.delete(run.T_world_object, picked, axis=0)

    run._state, run._judge, run._resettle = state, judge, resettle
    run._approach = lambda s, k: SIX_V[None]
    return run, calls, resettled


def test_emptying_removes_the_picked_part_and_excludes_a_failed_candidate():
    # state 0: candidates 0 and 1 fail, 2 succeeds; state 1: candidate 0 succeeds; state 2: three failures end it
    run, calls, resettled = _fake_run({(0, 2): True, (1, 0): True})
    rows = run.run()
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert [(r["state"], r["six_dof"]) for r in attempts] == [
        (0, False),
        (0, False),
        (0, True),
        (1, True),
        (2, False),
        (2, False),
        (2, False),
    ]
    # on state 0 the model tried candidates 0, 1, 2 (each failure excluded), never one twice
    six_on_0 = [i for s, i, kind in calls if s == 0 and kind == "six"]
    assert six_on_0 == [0, 1, 2]
    assert resettled == [0.0, 1.0]  # the picked instance (0 each time) was removed, then the next
    heap = rows[-1]
    assert heap["kind"] == "heap" and heap["removed"] == 2 and heap["left"] == 1 and heap["stop"] == "failures"


def test_all_arms_are_judged_on_the_same_heap_state_as_the_driving_arm():
    run, calls, _ = _fake_run({(0, 1): True})
    rows = run.run()
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert all(set(ARMS) <= set(r) for r in attempts)
    # each attempt makes five judge calls (6-DoF, 4-DoF, three baselines), all on that attempt's state
    assert len(calls) == 5 * len(attempts)
    for n, row in enumerate(attempts):
        assert {s for s, _, _ in calls[5 * n : 5 * n + 5]} == {row["state"]}
    # the 4-DoF arm judges the 6-DoF arm's candidate straight down (paired)
    for n in range(len(attempts)):
        (s6, i6, _), (s4, i4, kind4) = calls[5 * n], calls[5 * n + 1]
        assert calls[5 * n][2] == "six" and (s6, i6) == (s4, i4) and kind4 == "four"


def test_bootstrap_over_heaps_matches_the_hand_computed_interval():
    # heaps (3 of 4) and (1 of 2): resampling two heaps gives 6/8, 4/6 or 2/4 with probability
    # 1/4, 1/2, 1/4, so the 2.5 % and 97.5 % quantiles are 0.5 and 0.75
    assert bootstrap_ci(np.array([3, 1]), np.array([4, 2]), resamples=4000) == [0.5, 0.75]
    assert bootstrap_ci(np.array([2, 2, 2]), np.array([4, 4, 4])) == [0.5, 0.5]  # no spread, no width
    assert bootstrap_ci(np.array([]), np.array([])) is None


def test_the_lead_interval_resamples_both_arms_on_the_same_heaps():
    # heap 0: 6-DoF 2 of 2, 4-DoF 0 of 2; heap 1: both 1 of 2. Resampling two heaps, paired:
    # {0, 0} lead 1 (p 1/4), {0, 1} 3/4 - 1/4 = 0.5 (p 1/2), {1, 1} 0 (p 1/4)
    six, four = np.array([[2, 2], [1, 2]]), np.array([[0, 2], [1, 2]])
    assert bootstrap_lead_ci(six, four, resamples=4000) == [0.0, 1.0]
    assert bootstrap_lead_ci(six, four, resamples=4000, level=0.4) == [0.5, 0.5]
    # arms alike on every heap, heaps unlike: paired draws never differ (unpaired ones would, by up to 1)
    alike = np.array([[2, 2], [0, 2]])
    assert bootstrap_lead_ci(alike, alike) == [0.0, 0.0]
    assert (
        bootstrap_lead_ci(six, np.array([[0, 0], [0, 0]])) is None and bootstrap_lead_ci(np.zeros((0, 2)), four) is None
    )


def test_summary_reports_every_key_of_the_table():
    run, _, _ = _fake_run({(0, 2): True, (1, 0): True})
    rows = run.run()
    for r in rows:
        if r["kind"] == "state":
            r.update(
                ceiling_six_dof=True, ceiling_four_dof=r["state"] == 0, feasible=4, feasible_6dof=4, vertical_fails=1
            )
    out = summarise(rows, {"tee": False})["tee"]
    assert {"six_dof", "four_dof", "attempts", "heaps", "wide", "six_dof_ci", "four_dof_ci", "discordant", "clearance",
            "ceiling_six_dof", "ceiling_four_dof", "vertical_fails_share", "baselines"} <= set(out)  # fmt: skip
    assert out["six_dof"] == pytest.approx(2 / 7, abs=1e-4) and out["four_dof"] == 0.0 and out["attempts"] == 7
    assert out["discordant"] == {"six_only": 2, "four_only": 0}
    assert out["lead"] == pytest.approx(2 / 7, abs=1e-4) and len(out["lead_ci"]) == 2
    assert out["lead_ci"][0] <= out["lead"] <= out["lead_ci"][1]
    assert out["clearance"]["parts_removed_share"] == pytest.approx(2 / 3, abs=1e-4)
    assert out["ceiling_four_dof"] == pytest.approx(1 / 3, abs=1e-4) and out["vertical_fails_share"] == 0.25
    assert set(out["baselines"]) == {"random", "topmost", "analytic"}


def test_pick_records_of_attempt_rows_pass_the_validator(tmp_path):
    run, _, _ = _fake_run({(0, 2): True})
    rows = run.run()
    for r in rows:
        if r["kind"] == "state":
            r["scene_file"] = f"s{r['state']}.tif"
    records = pick_records(rows, "log_scenes", "default")
    assert len(records) == 2 * sum(r["kind"] == "attempt" for r in rows)
    path = tmp_path / "log.jsonl"
    path.write_text("".join(r.line() + "\n" for r in records))
    back = read_pick_log(path)
    assert {r.approach for r in back} == {"6dof", "4dof"}
    assert [r.failure_cause for r in back[:2]] == ["collision", "collision"] and back[4].outcome == "success"


def test_the_pick_log_gives_the_four_dof_arm_its_own_grasp_and_skips_an_abstention():
    base = {"kind": "attempt", "part": "flange", "heap": 0, "state": 0, "width_m": 0.02, "approach_v": [0.0, 0.0, -0.1],
            "reason_six": "feasible", "six_dof": True}  # fmt: skip
    rows = [
        {"kind": "state", "part": "flange", "heap": 0, "state": 0, "scene_file": "s0.tif"},
        {**base, "attempt": 0, "candidate": "00000000000000aa", "score": 0.9, "center_m": [0.0, 0.0, 0.6],
         "closing": [1.0, 0.0, 0.0], "four_dof": False, "reason_four": "not_antipodal",
         "candidate_four": "00000000000000bb", "score_four": 0.7, "width_four_m": 0.03,
         "center_four_m": [0.05, 0.0, 0.62], "closing_four": [0.0, 1.0, 0.0]},
        {**base, "attempt": 1, "candidate": "00000000000000cc", "score": 0.8, "center_m": [0.0, 0.0, 0.6],
         "closing": [1.0, 0.0, 0.0], "four_dof": None, "reason_four": "blocked"},
    ]  # fmt: skip
    records = pick_records(rows, "log_scenes", "default")
    assert [(r.approach, r.extra["sim_candidate_id"]) for r in records] == [
        ("6dof", "00000000000000aa"), ("4dof", "00000000000000bb"), ("6dof", "00000000000000cc")
    ]  # fmt: skip
    four = records[1]
    assert four.width_m == 0.03 and four.extra["score"] == 0.7 and four.failure_cause is not None
    np.testing.assert_allclose(four.T_camera_gripper[:3, 3], [0.05, 0.0, 0.62])


def test_with_its_own_order_the_four_dof_arm_tries_its_own_candidates_once_each():
    run, calls, _ = _fake_run({}, candidates=4, four_order=[2, 1, 3, 0])  # every attempt fails: 3 on state 0
    attempts = [r for r in run.run() if r["kind"] == "attempt"]
    starts = [i for i, c in enumerate(calls) if c[2] == "six"]  # each attempt: 6-DoF, 4-DoF, [the same], baselines
    per_attempt = [calls[a:b] for a, b in zip(starts, [*starts[1:], len(calls)], strict=True)]
    six, four = [c[0][1] for c in per_attempt], [c[1][1] for c in per_attempt]
    assert six == [0, 1, 2] and four == [2, 1, 3] and all(c[1][2] == "four" for c in per_attempt)
    assert ["candidate_four" in r for r in attempts] == [True, False, True]
    # where the 4-DoF arm tried another candidate, the 6-DoF arm's grasp is judged straight down as well
    assert [c[2][1:] for c, r in zip(per_attempt, attempts, strict=True) if "candidate_four" in r] == [
        (0, "four"),
        (2, "four"),
    ]
    assert [r["four_dof_same"] for r in attempts] == [False] * 3 and "four_dof_same" in ARMS
    assert all(r["score_four"] == pytest.approx(float(np.linspace(0.9, 0.1, 4)[k])) for r, k in
               zip([attempts[0], attempts[2]], (2, 3), strict=True))  # fmt: skip


@pytest.mark.slow
def test_a_small_heap_is_emptied_and_its_pick_log_validates_and_the_run_resumes(tmp_path):
    gripper = Gripper.load(default_gripper_file())
    config = EvaluateConfig(parts=("bracket",), heaps=1, count_min=3, count_max=3, max_attempts=4)
    rows_path, log = tmp_path / "rows.jsonl", tmp_path / "picks.jsonl"
    result = evaluate(config, gripper, progress=False, rows_path=rows_path, pick_log=log)
    row = result["per_part"]["bracket"]
    assert 1 <= row["attempts"] <= 4 and row["heaps"] == 1 and "ceiling_six_dof" in row
    errors = row["approach_error_deg"]
    assert errors["count"] > 0 and set(errors) >= {"model", "analytic", "center_dot", "where_analytic_collides"}
    assert 0 <= errors["model"]["mean"] <= errors["model"]["p90"] <= 180
    records = read_pick_log(log)
    assert len(records) == 2 * row["attempts"]
    assert all(r.scene_path(log).is_file() for r in records)
    again = evaluate(config, gripper, progress=False, rows_path=rows_path)  # resumes: nothing left to run
    assert again["resumed_heaps"] == 1 and again["per_part"]["bracket"]["attempts"] == row["attempts"]
    assert json.loads(rows_path.read_text().splitlines()[0])["kind"] == "config"


@pytest.mark.slow
def test_with_the_collision_check_each_arm_tries_the_candidates_free_in_the_depth_first(tmp_path):
    from model.collision import CollisionCheckConfig

    gripper = Gripper.load(default_gripper_file())
    config = EvaluateConfig(parts=("bracket",), heaps=1, count_min=12, count_max=12, max_attempts=2, ceilings=False,
                            collision_check=True)  # fmt: skip
    run = HeapRun("bracket", 0, 0, config, cached_model(None), gripper)
    s = run._state(0)
    free = s["row"].observed_free
    assert 0 < free["six"] < len(s["candidates"]) and 0 < free["four"] < len(s["candidates"])  # a heap has both
    scores = s["scores"][s["six_order"]]
    assert np.all(np.diff(scores[: free["six"]]) <= 0) and np.all(np.diff(scores[free["six"] :]) <= 0)
    assert sorted(s["six_order"]) == sorted(s["four_order"]) == list(range(len(s["candidates"])))
    assert s["approach_v"].shape == (len(s["candidates"]), 3)
    assert CollisionCheckConfig().max_hits == 0
    result = evaluate(config, gripper, progress=False, rows_path=tmp_path / "rows.jsonl")
    assert result["per_part"]["bracket"]["attempts"] >= 1
    assert json.loads((tmp_path / "rows.jsonl").read_text().splitlines()[0])["collision_check"] is True


def test_a_baseline_that_succeeded_on_a_state_is_not_judged_again_there():
    def row(state, attempt, random):
        return {"kind": "attempt", "part": "tee", "heap": 0, "state": state, "attempt": attempt, "six_dof": False,
                "four_dof": False, "reason_six": "collision", "reason_four": "collision", "random": random}  # fmt: skip

    rows = [row(0, 0, False), row(0, 1, True), row(0, 2, None), row(0, 3, False), row(1, 4, False)]
    random = summarise(rows, {"tee": False})["tee"]["baselines"]["random"]
    assert random["attempts"] == 3 and random["successes"] == 1  # attempts 2 and 3 came after its success


def test_approach_error_summary_gives_mean_and_p90_overall_and_where_the_analytic_direction_collides():
    from sim.evaluate import approach_error_summary

    states = [
        {"model": [1.0, 2.0, 3.0], "analytic": [0.0, 10.0, 20.0], "center_dot": [5.0, 5.0, 5.0], "analytic_collides": [0, 1, 1]},
        {"model": [4.0], "analytic": [30.0], "center_dot": [5.0], "analytic_collides": [1]},
        {"model": [], "analytic": [], "center_dot": [], "analytic_collides": []},
    ]  # fmt: skip
    out = approach_error_summary(states)
    assert out is not None and out["count"] == 4
    assert out["model"] == {"mean": 2.5, "p90": pytest.approx(3.7)} and out["analytic"]["mean"] == 15.0
    collided = out["where_analytic_collides"]
    assert collided["count"] == 3 and collided["model"]["mean"] == 3.0 and collided["analytic"]["mean"] == 20.0
    assert approach_error_summary([]) is None


def test_each_attempt_says_whether_the_chosen_candidate_is_feasible_at_all():
    run, _, _ = _fake_run({(0, 1): True}, candidates=4)
    fake_state = run._state
    run._state = lambda k: {**fake_state(k), "feasible": np.array([False, True, True, False])}
    rows = run.run()
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert [r["chosen_feasible"] for r in attempts][:2] == [False, True]  # candidates 0, then 1 on state 0
    share = summarise(rows, {"tee": False})["tee"]["chosen_feasible"]
    assert share == round(sum(r["chosen_feasible"] for r in attempts) / len(attempts), 4)


def test_turning_the_approach_without_the_check_is_refused():
    from store.errors import ConfigError

    with pytest.raises(ConfigError, match="turn_approach needs collision_check"):
        EvaluateConfig(turn_approach=True)
    assert "turn_approach" not in EvaluateConfig().run_key()  # older rows files still resume


def test_a_rows_file_of_other_check_settings_is_not_resumed(tmp_path):
    from model.collision import CollisionCheckConfig
    from store.errors import ConfigError

    assert "check" not in EvaluateConfig().run_key()  # without the check its settings do not matter
    assert EvaluateConfig(collision_check=True).run_key()["check"] == CollisionCheckConfig().to_dict()
    gripper = Gripper.load(default_gripper_file())
    rows = tmp_path / "rows.jsonl"
    first = EvaluateConfig(parts=("bracket",), heaps=1, collision_check=True)
    rows.write_text(
        json.dumps({"kind": "config", **first.run_key(), "model": "model/default", "gripper": gripper.name}) + "\n"
    )
    other = EvaluateConfig(parts=("bracket",), heaps=1, collision_check=True,
                           check=CollisionCheckConfig(tip_clearance_m=0.006))  # fmt: skip
    with pytest.raises(ConfigError, match="other settings \\(check\\)"):
        evaluate(other, gripper, progress=False, rows_path=rows)


def _orders_on(depth_m: np.ndarray, v6: np.ndarray, score: float = 0.9, **config):
    """HeapRun._model_orders for one grasp 20 mm above a floor at 1 m (closing along x, width 20 mm)
    whose predicted approach is ``v6`` (1, 3) and score ``score``, on the depth ``depth_m``."""
    from types import SimpleNamespace

    from tests.model.synthetic import scene_from_depth

    cam = camera(640, 480, 1200.0)
    contacts = np.array([[[-0.01, 0.0, 0.98], [0.01, 0.0, 0.98]]])
    cands = candidates_from_contacts(contacts, cam, "s", 0.012)
    run = HeapRun.__new__(HeapRun)
    run.config = EvaluateConfig(parts=("tee",), collision_check=True, **config)
    run.gripper = Gripper.load(default_gripper_file())
    run.synth = SimpleNamespace(scene=scene_from_depth(depth_m.astype(np.float32), cam))
    row = StateRow(part="tee", heap=0, state=0, parts_in_bin=1, candidates=1)
    return run._model_orders(cands, np.array([score], np.float32), v6, row), row.to_dict()


def test_the_vertical_fallback_comes_straight_down_where_only_the_predicted_approach_is_blocked():
    depth = np.full((480, 640), 1.0)
    depth[240 + 12 : 240 + 60, 320 - 30 : 320 + 30] = 0.95  # a block beside the stroke, where the tilted palm sweeps
    tilt = np.radians(40.0)
    tilted = np.array([[0.0, np.sin(tilt), -np.cos(tilt)]]) * 0.1  # v: back along the approach, tilted over the block
    plain, row = _orders_on(depth, tilted)
    assert row["observed_free"] == {"six": 0, "four": 1} and not plain["vertical"].any()
    np.testing.assert_allclose(plain["approach_v"], tilted)
    fallback, row = _orders_on(depth, tilted, vertical_fallback=True)
    assert row["vertical_fallback"] == 1 and row["observed_free"]["six"] == 1 and fallback["vertical"].all()
    np.testing.assert_allclose(fallback["approach_v"], [[0.0, 0.0, -0.1]], atol=1e-12)
    clear, row = _orders_on(np.full((480, 640), 1.0), tilted, vertical_fallback=True)  # nothing blocks the tilt
    assert row["vertical_fallback"] == 0
    np.testing.assert_allclose(clear["approach_v"], tilted)
    with pytest.raises(Exception, match="vertical_fallback needs collision_check"):
        EvaluateConfig(vertical_fallback=True)


def _with_free(run, free: dict[int, tuple[int, int]]) -> None:
    """Each fake state says (and its row shows) how many candidates the check finds free at the
    head of each arm's order: ``free[state] = (six, four)``."""
    fake_state = run._state

    def state(k):
        s, counts = fake_state(k), {"six": free[k][0], "four": free[k][1]}
        return {**s, "free": counts, "row": dataclasses.replace(s["row"], observed_free=dict(counts))}

    run._state = state


def test_shaking_when_blocked_shakes_instead_of_trying_what_the_check_sees_collide():
    # state 0: one free candidate (0), it fails -> shake; state 1: one free, it fails -> shake;
    # state 2: candidate 0 succeeds; states 3 and 4: nothing free, shaken; state 5: still nothing -> "blocked"
    run, calls, _ = _fake_run({(2, 0): True}, parts=3, candidates=4)
    run.config = EvaluateConfig(parts=("tee",), collision_check=True, shake_when_blocked=True, max_shakes=2)
    _with_free(run, {k: (six, 2) for k, six in {0: 1, 1: 1, 2: 1, 3: 0, 4: 0, 5: 0}.items()})
    shaken: list[int] = []
    run._shake = lambda: shaken.append(len(calls))
    rows = run.run()
    six = [(state, index) for state, index, kind in calls if kind == "six"]
    assert six == [(0, 0), (1, 0), (2, 0)]  # never a candidate the check found blocked
    assert len(shaken) == 4  # after states 0 and 1, and twice on the blocked heap (states 3 and 4)
    heap = rows[-1]
    assert heap["stop"] == "blocked" and heap["shakes"] == 4 and heap["removed"] == 1
    states = [r for r in rows if r["kind"] == "state"]
    assert [bool(r.get("shaken")) for r in states] == [True, True, False, True, True, False]
    assert states[0]["four_free_left"] == 1  # the 4-DoF arm tried one of its two free ones there
    clearance = summarise(rows, {"tee": False})["tee"]["clearance"]
    assert clearance["shakes"] == 4 and clearance["shakes_per_pick"] == 4.0 and clearance["shakes_with_four_free"] == 4


@pytest.mark.slow
def test_a_shake_rearranges_a_real_heap_and_captures_it_again():
    gripper = Gripper.load(default_gripper_file())
    config = EvaluateConfig(parts=("flange",), heaps=1, count_min=10, count_max=10, collision_check=True,
                            shake_when_blocked=True)  # fmt: skip
    run = HeapRun("flange", 2, 0, config, cached_model(None), gripper)
    before_poses, before_depth = run.T_world_object.copy(), run.synth.scene.depth.copy()
    run._shake()
    assert len(run.T_world_object) >= len(before_poses) - 1
    n = min(len(run.T_world_object), len(before_poses))
    assert np.median(np.linalg.norm(run.T_world_object[:n, :3, 3] - before_poses[:n, :3, 3], axis=1)) > 0.005
    changed = np.abs(run.synth.scene.depth - before_depth) > 0.005
    assert changed.mean() > 0.02  # the new capture shows the new heap
    assert len(run.synth.gt.T_camera_object) == len(run.T_world_object)


def test_shaking_when_blocked_the_4dof_arm_abstains_where_it_has_nothing_free():
    run, _, _ = _fake_run({(0, 1): True}, parts=2, candidates=4)
    run.config = EvaluateConfig(parts=("tee",), collision_check=True, shake_when_blocked=True, max_shakes=1)
    _with_free(run, {0: (2, 1), 1: (0, 0), 2: (0, 0)})  # (six, four) free at the head of each arm's order
    run._shake = lambda: None
    rows = run.run()
    attempts = [r for r in rows if r["kind"] == "attempt"]
    assert [(r["six_dof"], r["four_dof"]) for r in attempts] == [(False, False), (True, None)]
    assert attempts[1]["reason_four"] == "blocked"
    summary = summarise(rows, {"tee": False})["tee"]
    assert summary["four_dof"] == 0.0 and summary["four_dof_attempts"] == 1 and summary["six_dof"] == 0.5
    assert summary["discordant"] == {"six_only": 0, "four_only": 0}  # only attempts both arms made are paired
    # the paper's 4-DoF never abstains: the 6-DoF arm's own grasp, straight down, on every attempt
    assert [r["four_dof_same"] for r in attempts] == [False, False] and summary["four_dof_same"] == 0.0
    assert summary["lead_same"] == 0.5 and summary["discordant_same"] == {"six_only": 1, "four_only": 0}


def test_the_attempted_ceiling_weighs_each_attempt_by_its_state_and_leaves_shaken_states_out():
    def state(k, ceiling, **extra):
        return {"kind": "state", "part": "channel", "heap": 0, "state": k, "ceiling_six_dof": ceiling,
                "ceiling_four_dof": False, "feasible_6dof": int(ceiling), "vertical_fails": 0, **extra}  # fmt: skip

    def attempt(k, n, success):
        return {"kind": "attempt", "part": "channel", "heap": 0, "state": k, "attempt": n, "six_dof": success,
                "four_dof": False, "reason_six": "feasible" if success else "width", "reason_four": "width"}  # fmt: skip

    # two attempts on a state with a feasible candidate, one on a state without, one shaken state (no attempt)
    rows = [state(0, True), attempt(0, 0, False), attempt(0, 1, True), state(1, False), attempt(1, 2, False),
            state(2, False, shaken=True)]  # fmt: skip
    out = summarise(rows, {"channel": True})["channel"]
    assert out["six_dof"] == pytest.approx(1 / 3, abs=1e-4)
    assert out["ceiling_six_dof"] == pytest.approx(1 / 3, abs=1e-4)  # every state
    assert out["ceiling_six_dof_attempted"] == pytest.approx(2 / 3, abs=1e-4)  # per attempt
    assert out["six_dof_of_ceiling"] == pytest.approx(0.5, abs=1e-4)


def test_with_a_minimum_score_a_free_candidate_the_model_doubts_is_not_free_for_either_arm():
    from store.errors import ConfigError

    floor, straight = np.full((480, 640), 1.0), np.array([[0.0, 0.0, -0.1]])
    sure, row = _orders_on(floor, straight, score=0.6, shake_when_blocked=True, min_score=0.5)
    assert sure["free"] == {"six": 1, "four": 1} and row["confident_free"] == {"six": 1, "four": 1}
    doubted, row = _orders_on(floor, straight, score=0.4, shake_when_blocked=True, min_score=0.5)
    assert doubted["free"] == {"six": 0, "four": 0} and row["confident_free"] == {"six": 0, "four": 0}
    assert row["observed_free"] == {"six": 1, "four": 1}  # the check alone still finds it free
    plain, row = _orders_on(floor, straight, score=0.4, shake_when_blocked=True)
    assert plain["free"] == {"six": 1, "four": 1} and "confident_free" not in row
    with pytest.raises(ConfigError, match="min_score needs shake_when_blocked"):
        EvaluateConfig(collision_check=True, min_score=0.5)
    with pytest.raises(ConfigError, match="min_score must be in"):
        EvaluateConfig(collision_check=True, shake_when_blocked=True, min_score=1.5)
    key = EvaluateConfig(collision_check=True, shake_when_blocked=True).run_key()
    assert "min_score" not in key  # older rows files resume
    assert EvaluateConfig(collision_check=True, shake_when_blocked=True, min_score=0.5).run_key()["min_score"] == 0.5
