"""The Picks tab driven through its methods: an attempt opens on its scene with the executed gripper,
its approach path and the swept points; filters, go-to by pick id, cause, note and labelling."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import viser

from annotator.catalog import SceneEntry
from annotator.factory import make_catalog, make_reader, make_sampler, make_scorer
from annotator.labels import LabelBook
from annotator.pick_match import MatchConfig
from annotator.picks import PickLogImporter
from bench.fake_browser import FakeBrowser, wait_for_views
from model.approach import four_dof_poses
from store.db import LabelStore
from store.write import write_point_map_tiff
from tests.annotator.synthetic import BOX_HALF_M, BOX_TOP_M, GRIPPER, box_scene, two_box_scene
from viewer.app import AppConfig, BinpickApp
from viewer.pick_overlay import SWEPT_RGB


def pose(closing: tuple[float, float, float]) -> list:
    return four_dof_poses(np.array([[0.0, 0.0, BOX_TOP_M]]), np.array([closing]))[0].tolist()


@pytest.fixture
def app(tmp_path: Path):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    write_point_map_tiff(scenes / "two.tiff", two_box_scene())
    write_point_map_tiff(scenes / "lone.tiff", box_scene(3))
    lines = [
        {"scene": "scenes/two.tiff", "T_camera_gripper": pose((1.0, 0.0, 0.0)), "width_m": 2 * BOX_HALF_M[0],
         "outcome": "failure", "failure_cause": "collision", "time": "2026-12-16T09:00:00Z", "model_version": "m1"},
        {"scene": "scenes/two.tiff", "T_camera_gripper": pose((0.0, 1.0, 0.0)), "width_m": 2 * BOX_HALF_M[1],
         "outcome": "success", "time": "2026-12-16T09:01:00Z", "model_version": "m2"},
        {"scene": "scenes/lone.tiff", "T_camera_gripper": pose((1.0, 0.0, 0.0)), "width_m": 2 * BOX_HALF_M[0],
         "outcome": "failure", "failure_cause": "dropped", "time": "2026-12-16T09:02:00Z"},
    ]  # fmt: skip
    log = tmp_path / "picks.jsonl"
    log.write_text("".join(json.dumps(x) + "\n" for x in lines))
    store = LabelStore.open(tmp_path / "labels.db")
    reader, sampler = make_reader(), make_sampler(GRIPPER)
    PickLogImporter(store, reader, sampler, GRIPPER, MatchConfig()).run(log)
    entries = [SceneEntry("lone.tiff", path=scenes / "lone.tiff"), SceneEntry("two.tiff", path=scenes / "two.tiff")]
    catalog = make_catalog(
        entries, GRIPPER, LabelBook(store), reader=reader, sampler=sampler, scorer=make_scorer(GRIPPER, use_model=False)
    )
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    binpick = BinpickApp(server, catalog, AppConfig(operator="ana", picks_first=True))
    browser = FakeBrowser(server.get_port())
    (view,) = wait_for_views(binpick, 1)
    yield view
    binpick.close()
    browser.close()
    server.stop()
    store.close()


def test_a_new_tab_opens_the_first_failed_attempt_with_its_collision_points(app):
    view = app
    picks = view.gui.picks
    assert picks.open is not None and picks.open.failure_cause == "collision"
    assert view.grasps.scene_id == picks.open.scene_id and view.state.scene_index == 1
    assert int(view.grasps.candidates.ids[view.state.selected]) == picks.open.candidate_id
    T = np.asarray(picks.open.T_camera_gripper)
    assert np.allclose(view.gripper.frame.position, T[:3, 3], atol=1e-6)  # the executed gripper at its pose
    scene = view.client.scene
    path = scene.get_handle_by_name("/bin/pick/path")
    assert path is not None and path.points.shape == (3, 2, 3)
    swept = scene.get_handle_by_name("/bin/pick/swept")
    assert (
        swept is not None and len(swept.points) >= 3 and tuple(np.asarray(swept.colors).reshape(-1, 3)[0]) == SWEPT_RGB
    )
    assert np.all(np.asarray(swept.points)[:, 0] > BOX_HALF_M[0])  # on the neighbouring part
    assert "pick #1" in picks.detail.content and "cloud points in the gripper's swept volume" in picks.detail.content
    assert view.state.cloud_color == "intensity"
    picks.set_show_swept(False)
    assert scene.get_handle_by_name("/bin/pick/swept") is None


def test_a_grasp_in_free_space_shows_no_red_points_and_alternatives_toggle(app):
    view, picks = app, app.gui.picks
    assert view.go_to("pick 2") is not None  # the go-to box opens a pick by its id
    assert picks.open.id == 2 and picks.open.success
    scene = view.client.scene
    assert scene.get_handle_by_name("/bin/pick/swept") is None
    assert scene.get_handle_by_name("/bin/pick/path") is not None
    picks.set_show_alternatives(True)
    alternatives = scene.get_handle_by_name("/bin/pick/alternatives")
    assert alternatives is not None and len(alternatives.points) == 4 * min(5, len(view.grasps) - 1)  # rectangles
    view.next()  # another candidate: the attempt's drawing goes
    assert scene.get_handle_by_name("/bin/pick/path") is None
    assert view.go_to("#3") is not None and view.state.scene_index == 0


def test_filters_list_the_attempts_passing(app):
    picks = app.gui.picks
    assert len(picks.attempts.options) == 4  # the prompt and three attempts
    picks.set_filter(outcome="failure")
    assert [o.split()[0] for o in picks.attempts.options[1:]] == ["#1", "#3"]
    picks.set_filter(cause="dropped")
    assert [o.split()[0] for o in picks.attempts.options[1:]] == ["#3"]
    picks.set_filter(outcome="any", cause="any", model="m2")
    assert [o.split()[0] for o in picks.attempts.options[1:]] == ["#2"]
    picks.set_filter(model="any", scene=next(s for s in picks.scene.options if s.startswith("lone")))
    assert [o.split()[0] for o in picks.attempts.options[1:]] == ["#3"]


def test_the_operator_corrects_the_cause_notes_and_labels_the_grasp(app):
    view, picks = app, app.gui.picks
    store = view.app.book.store
    view.go_to("#3")
    cid = picks.open.candidate_id
    assert store.current_labels().get(cid) is None  # dropped: no robot label
    picks.set_cause("slipped")
    assert store.pick_attempt(3).failure_cause == "slipped" and store.pick_attempt(3).cause_set_by == "ana"
    assert store.current_labels()[cid] == "infeasible"
    picks.save_note("the part turned in the jaws")
    assert store.pick_attempt(3).notes == "the part turned in the jaws"
    assert "the part turned in the jaws" in picks.detail.content
    view.label("feasible")  # F on the open attempt's grasp, as usual
    assert store.operator_labels(cid) == {"robot": "infeasible", "ana": "feasible"}
    assert store.robot_agreement()["candidates"] >= 1


def test_the_pick_overlays_are_drawn_in_pixels_the_details_as_a_table_and_c_looks_from_above(app):
    view, picks = app, app.gui.picks
    picks.set_show_alternatives(True)
    scene = view.client.scene
    for name, least_px in (("/bin/pick/alternatives", 3.0), ("/bin/pick/path", 2.0)):
        handle = scene.get_handle_by_name(name)
        assert handle.thickness_units == "screen" and handle.thickness >= least_px, name
    assert "| log line 1 |" in picks.detail.content and "\n|---|---|\n" in picks.detail.content
    assert "| failure\\_cause | collision |" in picks.detail.content
    assert "=" not in picks.detail.content  # no key=value dump
    cam = view.client.camera
    look_at = np.asarray(cam.look_at, np.float64)
    cam.position = look_at + np.array([1.0, 0.2, 0.05])  # a view from the side, through the wall
    view.centre()  # key C
    offset = np.asarray(cam.position, np.float64) - np.asarray(cam.look_at, np.float64)
    assert offset[2] / np.linalg.norm(offset) >= np.cos(np.radians(30.0)) - 1e-6  # from above the bin
    assert np.linalg.norm(offset) <= 0.30 + 1e-6
    middle = view.scene_view.centre_world() - np.asarray(cam.look_at, np.float64)
    assert offset[:2] @ middle[:2] >= 0  # leaning towards the bin's middle: over the inside, not the wall
