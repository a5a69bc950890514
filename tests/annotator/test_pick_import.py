"""Importing pick logs: all or nothing, --skip-bad, pose matching, re-import, robot labels, agreement."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from annotator.factory import make_reader, make_sampler
from annotator.pick_match import MatchConfig
from annotator.picks import PickImportError, PickLogImporter
from model.approach import four_dof_poses
from store.candidates import id_to_hex
from store.db import LabelStore
from store.write import write_point_map_tiff
from tests.annotator.synthetic import GRIPPER, box_scene

TIME = "2026-12-16T10:00:0{}.000Z"


@pytest.fixture
def scene_file(tmp_path: Path) -> Path:
    path = tmp_path / "scenes" / "box.tiff"
    path.parent.mkdir()
    write_point_map_tiff(path, box_scene(0, 640, 512))
    return path


@pytest.fixture
def store(tmp_path: Path):
    with LabelStore.open(tmp_path / "labels.db") as s:
        yield s


def importer(store: LabelStore, reader=None, match: MatchConfig | None = None) -> PickLogImporter:
    return PickLogImporter(store, reader or make_reader(), make_sampler(GRIPPER), GRIPPER, match or MatchConfig())


def sampled(scene_file: Path):
    return make_sampler(GRIPPER)(make_reader()(scene_file))


def write_log(path: Path, lines: list[object]) -> Path:
    path.write_text("".join((x if isinstance(x, str) else json.dumps(x)) + "\n" for x in lines))
    return path


def candidate_line(cid: int, outcome: str = "success", i: int = 0, **extra) -> dict:
    return {
        "scene": "scenes/box.tiff",
        "candidate_id": id_to_hex(cid),
        "outcome": outcome,
        "time": TIME.format(i),
        **extra,
    }


def pose_line(T: np.ndarray, width: float, outcome: str = "failure", i: int = 0, **extra) -> dict:
    return {
        "scene": "scenes/box.tiff", "T_camera_gripper": T.tolist(), "width_m": width, "outcome": outcome,
        "time": TIME.format(i), **extra,
    }  # fmt: skip


def mixed_log(tmp_path: Path, scene_file: Path) -> Path:
    c = sampled(scene_file)
    return write_log(
        tmp_path / "picks.jsonl",
        [
            candidate_line(int(c.ids[0]), i=1),
            '{"scene": "scenes/box.tiff", "outcome": ',  # malformed
            candidate_line(int(c.ids[1]), "failure", i=3, failure_cause="collision", cell="west", part="box"),
            {**candidate_line(int(c.ids[2]), i=4), "scene": "scenes/gone.tiff"},  # missing scene
        ],
    )


def test_a_log_with_bad_lines_is_refused_whole_naming_every_bad_line(tmp_path, scene_file, store):
    log = mixed_log(tmp_path, scene_file)
    with pytest.raises(PickImportError) as caught:
        importer(store).run(log)
    assert [e.line for e in caught.value.errors] == [2, 4]
    assert "gone.tiff" in str(caught.value) and f"{log}:2:" in str(caught.value)
    assert store.pick_attempts() == [] and store.scenes() == [] and store.events() == []


def test_skip_bad_imports_the_good_lines_names_the_bad_ones_and_keeps_unknown_keys(tmp_path, scene_file, store):
    result = importer(store).run(mixed_log(tmp_path, scene_file), skip_bad=True)
    assert (result.imported, result.matched, result.duplicates) == (2, 2, 0)
    assert [e.line for e in result.skipped] == [2, 4]
    assert result.to_json()["skipped"][0]["line"] == 2
    attempts = store.pick_attempts()
    assert [a.log_line for a in attempts] == [1, 3]
    assert attempts[1].record["cell"] == "west" and attempts[1].record["part"] == "box"
    assert store.pick_stats()["by_part"] == {"box": {"attempts": 1, "successes": 0, "rate": 0.0}}


def test_a_pose_is_matched_to_its_candidate_and_one_beyond_the_tolerance_is_not(tmp_path, scene_file, store):
    c = sampled(scene_file)
    T = four_dof_poses(c.center_m[:1].astype(np.float64), c.closing_m[:1])[0]
    off = T.copy()
    off[:3, 3] -= T[:3, 2] * 0.012  # 12 mm back along the approach, above every candidate: beyond 5 mm
    near = T.copy()
    near[:3, 3] += T[:3, 1] * 0.002  # 2 mm along the jaw
    width = float(c.width_m[0])
    log = write_log(tmp_path / "p.jsonl", [pose_line(near, width, i=1), pose_line(off, width, i=2)])
    result = importer(store).run(log)
    assert (result.imported, result.matched, result.created) == (2, 1, 1)
    first, second = store.pick_attempts()
    assert first.candidate_id == int(c.ids[0]) and first.matched
    assert second.candidate_id != int(c.ids[0]) and second.matched is False
    assert np.allclose(second.T_camera_gripper, off)
    rows = store.db.execute("SELECT source FROM candidates WHERE id = ?", (second.candidate_id,)).fetchall()
    assert rows == [("pick",)]
    assert store.scene(first.scene_id).path == scene_file.absolute()  # registered as serve would


def test_a_robot_pose_in_the_base_frame_is_converted_through_the_scenes_camera_pose(tmp_path, scene_file, store):
    T_world_camera = np.eye(4)
    T_world_camera[:3, 3] = (0.5, -0.2, 1.0)
    base = make_reader()

    def reader(path, *capture):
        return dataclasses.replace(base(path, *capture), T_world_camera=T_world_camera)

    c = sampled(scene_file)
    T = four_dof_poses(c.center_m[:1].astype(np.float64), c.closing_m[:1])[0]
    line = pose_line(T, float(c.width_m[0]), "success")
    line["T_world_gripper"] = (T_world_camera @ T).tolist()
    del line["T_camera_gripper"]
    result = importer(store, reader).run(write_log(tmp_path / "w.jsonl", [line]))
    assert result.matched == 1 and store.pick_attempts()[0].candidate_id == int(c.ids[0])


def test_a_reimport_adds_nothing(tmp_path, scene_file, store):
    c = sampled(scene_file)
    T = four_dof_poses(c.center_m[:1].astype(np.float64), c.closing_m[:1])[0]
    T[:3, 3] -= T[:3, 2] * 0.012
    lines = [candidate_line(int(c.ids[0]), i=1), pose_line(T, 0.03, i=2, failure_cause="missed")]
    untimed = candidate_line(int(c.ids[1]), "failure", failure_cause="slipped")
    del untimed["time"]
    log = write_log(tmp_path / "p.jsonl", [*lines, untimed])
    importer(store).run(log)
    events, candidates = len(store.events()), store.stats()["candidates"]
    again = importer(store).run(log)
    assert (again.imported, again.duplicates, again.created) == (0, 3, 0)
    assert len(store.pick_attempts()) == 3 and len(store.events()) == events
    assert store.stats()["candidates"] == candidates


def test_outcomes_become_robot_label_events_and_a_4dof_outcome_labels_the_4dof_grasp(tmp_path, scene_file, store):
    c = sampled(scene_file)
    ids = [int(i) for i in c.ids[:4]]
    log = write_log(
        tmp_path / "p.jsonl",
        [
            candidate_line(ids[0], i=1, approach="6dof", model_version="m7"),
            candidate_line(ids[1], "failure", i=2, failure_cause="collision"),
            candidate_line(ids[2], "failure", i=3, failure_cause="dropped"),
            candidate_line(ids[3], "success", i=4, approach="4dof"),
        ],
    )
    importer(store).run(log)
    events = store.events()
    assert [(e.candidate_id, e.label, e.source, e.operator) for e in events] == [
        (ids[0], "feasible", "robot", "robot"),
        (ids[1], "infeasible", "robot", "robot"),
        (ids[3], "feasible", "robot", "robot"),
    ]
    assert events[0].model_version == "m7" and events[1].failure_cause == "collision"
    current = store.current_labels()
    assert current == {ids[0]: "feasible", ids[1]: "infeasible"}  # the 4-DoF success is not the 6-DoF grasp's
    approach = store.db.execute("SELECT approach FROM label_events ORDER BY id").fetchall()
    assert approach == [("6dof",), ("6dof",), ("4dof",)]
    stats = store.pick_stats()
    assert stats["by_approach"]["4dof"] == {"attempts": 1, "successes": 1, "rate": 1.0}
    assert stats["by_cause"] == {"collision": {"failures": 1, "share": 0.25}, "dropped": {"failures": 1, "share": 0.25}}


def test_robot_events_count_in_the_agreement_with_operators(tmp_path, scene_file, store):
    c = sampled(scene_file)
    ids = [int(i) for i in c.ids[:3]]
    log = write_log(
        tmp_path / "p.jsonl",
        [
            candidate_line(ids[0], i=1),
            candidate_line(ids[1], "failure", i=2, failure_cause="slipped"),
            candidate_line(ids[2], "failure", i=3, failure_cause="missed"),
        ],
    )
    importer(store).run(log)
    store.append_label(ids[0], "feasible", "ana")  # agrees
    store.append_label(ids[1], "feasible", "ana")  # disagrees
    store.append_label(ids[1], "infeasible", "ben")
    agreement = store.stats()["robot_agreement"]
    assert (agreement["candidates"], agreement["agreeing"], agreement["fraction"]) == (2, 1, 0.5)
    assert agreement["by_operator"] == {
        "ana": {"candidates": 2, "agreeing": 1},
        "ben": {"candidates": 1, "agreeing": 1},
    }
    assert store.stats()["label_events"]["by_source"]["robot"] == 3


def test_correcting_a_cause_moves_the_robot_label(tmp_path, scene_file, store):
    c = sampled(scene_file)
    cid = int(c.ids[0])
    importer(store).run(write_log(tmp_path / "p.jsonl", [candidate_line(cid, "failure", i=1, failure_cause="dropped")]))
    (pick,) = store.pick_attempts()
    assert store.current_labels() == {}
    store.set_pick_cause(pick.id, "collision", "ana")
    assert store.current_labels() == {cid: "infeasible"}
    changed = store.set_pick_cause(pick.id, "double_pick", "ana")
    assert store.current_labels() == {} and changed.cause_set_by == "ana" and changed.failure_cause == "double_pick"
    assert store.set_pick_note(pick.id, " jaw hit the wall ").notes == "jaw hit the wall"
    assert store.pick_attempts(outcome="failure", cause="double_pick")[0].id == pick.id


def test_retrain_and_report_take_the_robots_labels_with_source_robot(tmp_path, scene_file, store):
    from annotator.labelled_data import LabelRule, training_labels

    c = sampled(scene_file)
    ids = [int(i) for i in c.ids[:3]]
    log = write_log(
        tmp_path / "p.jsonl",
        [
            candidate_line(ids[0], i=1),
            candidate_line(ids[1], "failure", i=2, failure_cause="collision"),
            candidate_line(ids[2], "success", i=3, approach="4dof"),  # the 4-DoF grasp: not a training label
        ],
    )
    importer(store).run(log)
    assert len(training_labels(store)) == 0  # people's labels only, by default
    robot = training_labels(store, LabelRule(sources=("robot",)))
    assert dict(zip(robot.ids.tolist(), robot.label.tolist(), strict=True)) == {ids[0]: 1, ids[1]: 0}
    assert set(robot.operators.tolist()) == {"robot"}


def test_a_bad_line_after_batches_already_written_rolls_the_whole_log_back(tmp_path, scene_file, store, monkeypatch):
    import annotator.picks

    monkeypatch.setattr(annotator.picks, "BATCH_LINES", 2)  # lines 1-4 are written in two batches first
    c = sampled(scene_file)
    lines: list[object] = [candidate_line(int(c.ids[k]), i=k) for k in range(4)]
    lines.append(candidate_line(int(c.ids[0]) ^ 1, i=5))  # not a candidate: found in the last batch
    with pytest.raises(PickImportError, match=r":5: candidate_id: .* is not a candidate"):
        importer(store).run(write_log(tmp_path / "p.jsonl", lines))
    assert store.pick_attempts() == [] and store.scenes() == [] and store.events() == []
    assert store.stats()["candidates"] == 0


def test_a_log_changed_between_the_two_passes_is_refused_and_nothing_written(tmp_path, scene_file, store):
    from store.picklog import PickLogRefused

    c = sampled(scene_file)
    log = write_log(tmp_path / "p.jsonl", [candidate_line(int(c.ids[0]), "failure", i=1)])
    base = make_reader()

    def reader(path, *capture):  # the robot rewrites the log while its scenes are read
        log.write_text(log.read_text().replace('"failure"', '"success"'))
        return base(path, *capture)

    with pytest.raises(PickLogRefused, match="changed while it was imported"):
        importer(store, reader).run(log)
    assert store.pick_attempts() == [] and store.scenes() == []


def test_a_retried_transaction_reads_the_second_pass_again_from_the_start(tmp_path, scene_file, store, monkeypatch):
    c = sampled(scene_file)
    T = four_dof_poses(c.center_m[:1].astype(np.float64), c.closing_m[:1])[0]
    T[:3, 3] -= T[:3, 2] * 0.012  # no candidate there: one is made
    log = write_log(tmp_path / "p.jsonl", [candidate_line(int(c.ids[0]), i=1), pose_line(T, 0.03, i=2)])
    original = LabelStore.import_picks

    def busy_once(self, batches):  # as connection.write does when a transaction meets a busy database
        for _ in batches():
            pass
        return original(self, batches)

    monkeypatch.setattr(LabelStore, "import_picks", busy_once)
    result = importer(store).run(log)
    assert (result.imported, result.created, result.scenes_added, result.skipped) == (2, 1, 1, [])
    assert len(store.pick_attempts()) == 2 and len(store.scenes()) == 1
