"""The app driven through its own methods with a real ViserServer; asserts on nodes, GUI state and rows."""

from __future__ import annotations

import time

import numpy as np

from annotator.queue import DISPUTED, FEASIBLE, NONE
from viewer.candidate_overlay import LABEL_COLORS
from viewer.frames import transform
from viewer.scene_view import DEFAULT_MAX_POINTS


def test_connect_selects_the_first_queued_candidate_and_draws_the_scene(served):
    view = served.connect()
    session = view.session
    first = int(np.argmin(np.abs(view.grasps.scores - 0.5)))
    assert view.state.selected == first == session.queue[0]
    scene = view.client.scene
    cloud = scene.get_handle_by_name("/bin/cloud")
    drawn = min(int(view.grasps.scene.valid.sum()), DEFAULT_MAX_POINTS)  # the display budget
    assert cloud is not None and len(cloud.points) == drawn
    assert cloud.points.dtype == np.float16
    jaws = scene.get_handle_by_name("/bin/candidates/jaws")
    assert jaws is not None and jaws.points.shape == (2 * len(view.grasps), 2, 3)
    assert scene.get_handle_by_name("/bin/candidates/selected") is not None
    assert view.gripper.frame.visible
    assert np.allclose(view.gripper.frame.position, view.grasps.candidates.center_m[first], atol=1e-6)
    assert scene.get_handle_by_name("/bin/prediction/arrows") is not None
    centre_world = transform(view.scene_view.T_world_camera, view.grasps.candidates.center_m[first])
    assert np.allclose(view.state.camera_look_at, centre_world, atol=1e-6)
    assert np.allclose(view.client.camera.look_at, centre_world, atol=1e-6)
    assert "candidate" in view.gui.candidate.content and "physics" in view.gui.hints.content
    assert view.gui.crop.image.shape[2] == 3 and view.gui.crop.image.std() > 0


def test_label_writes_a_row_recolours_and_moves_on(served):
    view = served.connect("ana")
    first = view.state.selected
    view.label("feasible")
    (event,) = served.store.events()
    assert (event.label, event.operator, event.source) == ("feasible", "ana", "human")
    assert event.candidate_id == int(view.grasps.candidates.ids[first])
    assert view.state.selected != first and view.state.selected == view.session.queue[1]
    assert view.session.labels.codes[first] == FEASIBLE
    jaws = view.client.scene.get_handle_by_name("/bin/candidates/jaws")
    assert tuple(jaws.colors[2 * first, 0]) == LABEL_COLORS[FEASIBLE]
    assert view.gui.recent[0].visible and not view.gui.recent[1].visible


def test_undo_appends_an_undo_event_and_returns_to_the_candidate(served):
    view = served.connect()
    first = view.state.selected
    view.label("infeasible")
    view.undo()
    events = served.store.events()
    assert [e.label for e in events] == ["infeasible", "undo"]
    assert events[1].undoes_event_id == events[0].id
    assert served.store.current_labels() == {}
    assert view.state.selected == first and view.session.labels.codes[first] == NONE
    assert not view.gui.recent[0].visible


def test_skip_next_and_previous(served):
    view = served.connect()
    q = view.session.queue
    view.label("skip")
    assert served.store.current_labels() == {int(view.grasps.candidates.ids[q[0]]): "skip"}
    assert view.state.selected == q[1]
    view.next()
    assert view.state.selected == q[2]
    view.previous()
    view.previous()
    assert view.state.selected == q[0]


def test_filters_change_what_is_shown_and_queued(served):
    view = served.connect("ana")
    view.label("feasible")
    view.label("infeasible")
    view.set_filter(label="feasible")
    assert view.state.shown == 1 and len(view.session.queue) == 1
    assert view.gui.label_filter.value == "feasible"
    jaws = view.client.scene.get_handle_by_name("/bin/candidates/jaws")
    assert jaws.points.shape[0] == 2
    view.set_filter(label="all", score_range=(0.5, 1.0))
    expected = int(((view.grasps.scores >= 0.5) & (view.grasps.scores <= 1.0)).sum())
    assert view.state.shown == expected and view.state.selected in view.session.queue
    view.set_filter(score_range=(0.0, 1.0), operator="ana")
    assert view.state.shown == 2
    view.set_filter(operator="any", source="robot")
    assert view.state.shown == 0 and view.state.selected is None


def test_two_clients_keep_their_own_place_and_operator(served):
    a = served.connect("ana")
    b = served.connect("ben")
    q = a.session.queue
    assert (a.state.selected, b.state.selected) == (q[0], q[1])  # "anyone": the work is split
    a.label("feasible")
    assert b.session.labels.codes[q[0]] == FEASIBLE  # b sees a's label at once
    b.label("infeasible")
    b.label("feasible")
    rows = [(e.operator, e.label) for e in served.store.events()]
    assert rows == [("ana", "feasible"), ("ben", "infeasible"), ("ben", "feasible")]
    assert len({e.candidate_id for e in served.store.events()}) == 3  # nobody labelled twice
    assert a.state.selected not in (q[0], q[1]) and a.state.selected != b.state.selected
    assert a.state.operator == "ana" and b.state.operator == "ben"
    b.select(int(q[0]))  # on purpose, for agreement: a disagreement is kept
    b.label("infeasible")
    assert served.store.disagreements()[0].labels == {"ana": "feasible", "ben": "infeasible"}


def test_click_on_a_candidate_selects_it(served):
    view = served.connect()
    target = 3
    centre = transform(view.scene_view.T_world_camera, view.grasps.candidates.center_m[target])
    origin = centre + np.array([0.0, 0.05, 0.6])
    assert view.select_by_ray(origin, centre - origin) == target
    assert view.state.selected == target
    assert view.select_by_ray(origin, np.array([1.0, 0.0, 0.0])) is None
    assert view.state.selected == target


def test_feasible_against_physics_is_flagged(served):
    view = served.connect()
    wide = int(np.flatnonzero(view.grasps.candidates.width_m > 0.06)[0])
    view.select(wide)
    view.label("feasible")
    assert view.session.recent[0].flag and "outside the stroke" in view.session.recent[0].flag
    assert view.state.status.startswith("Label contradicts physics")
    assert "⚠" in view.gui.recent[0].label


def test_recent_decision_is_editable(served):
    view = served.connect()
    first = view.state.selected
    view.label("feasible")
    view.label("feasible")
    view.relabel(1, "infeasible")  # the older of the two
    cid = int(view.grasps.candidates.ids[first])
    assert served.store.current_labels()[cid] == "infeasible"
    assert view.state.selected == first
    assert [d.label for d in view.session.recent][:1] == ["infeasible"]


def test_scene_switch_replaces_cloud_and_candidates(served):
    view = served.connect()
    first_scene = view.scene_id
    view.open_scene(1)
    assert view.scene_id != first_scene and view.state.scene_index == 1
    assert view.gui.scene.value.startswith("2.")
    cloud = view.client.scene.get_handle_by_name("/bin/cloud")
    assert len(cloud.points) == min(int(view.grasps.scene.valid.sum()), DEFAULT_MAX_POINTS)
    assert view.state.selected == view.session.queue[0]


def test_four_dof_toggle_and_order(served):
    view = served.connect()
    view.set_six_dof(False)
    T = view.gripper.T_camera_gripper
    assert np.allclose(T[:3, 2], (0.0, 0.0, 1.0))
    assert view.gui.six_dof.value is False
    view.set_order("score")
    assert view.state.selected == int(np.argmax(view.grasps.scores))
    assert view.gui.order.value == "score"


def test_colour_by_score_and_cloud_options(served):
    view = served.connect()
    view.set_color_by("score")
    assert "score" in view.gui.legend.content
    jaws = view.client.scene.get_handle_by_name("/bin/candidates/jaws")
    best = int(np.argmax(view.grasps.scores))
    assert jaws.colors[2 * best, 0, 1] > jaws.colors[2 * best, 0, 0]  # green, not red
    view.set_cloud_color("depth")
    view.set_full_resolution(True)
    cloud = view.client.scene.get_handle_by_name("/bin/cloud")
    assert len(cloud.points) == int(view.grasps.scene.valid.sum()) > DEFAULT_MAX_POINTS  # every point


def test_next_scene_with_work_and_other_clients_recoloured(served):
    a, b = served.connect("ana"), served.connect("ben")
    b.set_skip_labelled_by("me")  # ben gives back his lease: ana labels the whole scene
    a.select(int(a.session.queue[0]))
    for _ in range(len(a.session.queue)):
        a.label("feasible")
    assert a.session.finished and a.state.status.startswith("Scene finished: N for the next scene with work")
    a.open_next_scene()
    assert a.state.scene_index == 1
    deadline = time.monotonic() + 5
    jaws = b.client.scene.get_handle_by_name("/bin/candidates/jaws")
    while tuple(jaws.colors[0, 0]) != LABEL_COLORS[FEASIBLE] and time.monotonic() < deadline:
        time.sleep(0.02)  # the other clients are recoloured in the background
        jaws = b.client.scene.get_handle_by_name("/bin/candidates/jaws")
    assert tuple(jaws.colors[0, 0]) == LABEL_COLORS[FEASIBLE]  # ben's view shows ana's labels
    assert "this scene 12 / 12" in b.gui.summary.content


def test_move_past_my_labels_only_gives_both_operators_the_same_grasp(served):
    a, b = served.connect("ana"), served.connect("ben")
    b.set_skip_labelled_by("me")
    head = a.state.selected
    a.label("feasible")
    b.next()
    b.previous()
    assert b.state.selected == head  # still ben's to label
    b.label("infeasible")
    assert b.session.labels.codes[head] == DISPUTED
    assert b.gui.skip_labelled_by.value == "me"


def test_a_disputed_candidate_can_be_selected_and_shows_as_disputed(served):
    a, b = served.connect("ana"), served.connect("ben")
    head = a.state.selected
    a.label("feasible")
    b.select(head)
    b.label("infeasible")
    b.select(head)
    assert b.state.selected == head and "label **disputed**" in b.gui.candidate.content


def test_operator_names_per_client(served):
    view = served.connect("ana")
    view.set_operator("bad;name")
    assert view.state.operator == "ana" and view.state.status.startswith("Operator name")
    view.set_operator("robot")
    assert view.state.operator == "ana" and "reserved" in view.state.status
    view.set_operator("carla")
    view.label("skip")
    assert served.store.events()[0].operator == "carla"


def test_a_decision_in_an_earlier_scene_can_be_revisited_and_changed(served):
    view = served.connect()
    first = view.state.selected
    cid = int(view.grasps.candidates.ids[first])
    view.label("feasible")
    view.open_scene(1)
    view.relabel(0, "infeasible")
    assert view.state.scene_index == 0 and view.state.selected == first
    assert served.store.current_labels()[cid] == "infeasible"
    view.open_scene(1)
    view.go_to_recent(0)
    assert view.state.scene_index == 0 and view.state.selected == first
