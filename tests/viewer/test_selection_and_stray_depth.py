"""A calm view: the selection is marked over everything (never hidden by the gripper or the arrow),
the arrow stops short of the grasp, and stray depth far outside the guards' working volume is not
drawn unless the View tab asks for it."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from annotator.catalog import SceneEntry
from bench.fake_browser import wait_for_views
from model.guards import GuardConfig, GuardReport, working_volume
from store.candidates import Candidates
from store.scene import Scene, sha256_arrays
from tests.annotator.synthetic import FLOOR_M, GRIPPER, box_candidates, box_scene
from tests.viewer.recording_browser import RecordingBrowser, node_messages
from viewer.prediction_overlay import ARROW_GAP

FAR_M, NEAR_M = 3.5, 0.2  # a speck metres behind the floor and one just in front of the camera


def _wait_for(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.02)


def scene_with_stray_depth() -> Scene:
    """box_scene(0) with two 8 x 8 blocks of stray depth: one far behind the floor, one near the camera."""
    scene = box_scene(0)
    depth = scene.depth.copy()
    depth[100:108, 10:18] = FAR_M
    depth[100:108, 30:38] = NEAR_M
    source = replace(scene.source, content_hash=sha256_arrays(depth, np.array([99])))
    return replace(scene, depth=depth, source=source)


class GuardedBoxSampler:
    """box_candidates, with the working volume the default guards estimate for the scene."""

    def sample_with_report(self, scene: Scene) -> tuple[Candidates, GuardReport]:
        _, report = working_volume(scene, GuardConfig(), GRIPPER.opening_max_m)
        return box_candidates(scene), report

    def __call__(self, scene: Scene) -> Candidates:
        return self.sample_with_report(scene)[0]


def _served_with_stray_depth(make_served):
    served = make_served(
        scenes=0, sampler=GuardedBoxSampler(), extra_entries=(SceneEntry("stray", scene=scene_with_stray_depth()),)
    )
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    (view,) = wait_for_views(served.app, 1)
    return served, browser, view


def _cloud_depths(browser: RecordingBrowser) -> np.ndarray:
    """Camera-frame z (m) of the points of the last cloud message the page got (float16 offsets
    from the cloud node's position, as viser sends them)."""
    messages = node_messages(browser.snapshot(), "/bin/cloud")
    cloud = [m for m in messages if m["type"] == "PointCloudMessage"][-1]
    position = [m for m in messages if m["type"] == "SetPositionMessage"][-1]["position"]
    points = np.asarray(cloud["props"]["points"], np.float32).reshape(-1, 3)
    return points[:, 2] + np.float32(position[2])


def test_planted_stray_depth_is_not_in_the_cloud_message_by_default(make_served):
    _, browser, view = _served_with_stray_depth(make_served)
    _wait_for(lambda: len(node_messages(browser.snapshot(), "/bin/cloud")) >= 2)
    z = _cloud_depths(browser)
    assert z.max() < FLOOR_M + 0.05 and z.min() > NEAR_M + 0.1  # neither block reached the page
    assert view.scene_view.sample is not None and view.scene_view.sample.hidden == 2 * 64
    assert view.gui.stray_count.content == "*128 points of stray depth hidden*"


def test_the_stray_depth_toggle_sends_every_point(make_served):
    _, browser, view = _served_with_stray_depth(make_served)
    view.set_full_resolution(True)  # every point, so every planted one
    view.set_show_stray(True)
    assert view.gui.show_stray.value is True

    def sent_both() -> bool:
        clouds = [m for m in node_messages(browser.snapshot(), "/bin/cloud") if m["type"] == "PointCloudMessage"]
        return len(clouds) >= 3

    _wait_for(sent_both)
    z = _cloud_depths(browser)
    assert np.isclose(z, FAR_M, atol=0.01).sum() == 64 and np.isclose(z, NEAR_M, atol=0.01).sum() == 64
    assert view.gui.stray_count.content == "*128 points of stray depth shown*"
    view.set_show_stray(False)
    assert view.scene_view.sample is not None and view.scene_view.sample.hidden == 128


def test_without_a_working_volume_nothing_is_hidden(served):
    view = served.connect("ana")  # box_candidates: a sampler without guards
    assert view.grasps is not None and view.grasps.guards is None
    assert view.scene_view.sample is not None and view.scene_view.sample.hidden == 0
    assert view.gui.stray_count.content == "*no stray depth in this scene*"


def test_the_selection_is_marked_on_top_of_everything_and_moves_with_it(served):
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    (view,) = wait_for_views(served.app, 1)
    assert view.grasps is not None and view.state.selected is not None
    marker = view.candidates.marker
    assert marker is not None and marker.depth_test is False  # drawn without a depth test
    centres = view.grasps.candidates.center_m
    np.testing.assert_allclose(marker.position, centres[view.state.selected], atol=1e-6)
    view.next()
    np.testing.assert_allclose(marker.position, centres[view.state.selected], atol=1e-6)
    assert view.candidates.marker is marker and view.candidates.highlight is not None

    def positions() -> list[list[float]]:
        sent = node_messages(browser.snapshot(), "/bin/candidates/selected_marker")
        return [m["position"] for m in sent if m["type"] == "SetPositionMessage"]

    _wait_for(lambda: len(positions()) >= 2)
    np.testing.assert_allclose(positions()[-1], centres[view.state.selected], atol=1e-6)
    sent = node_messages(browser.snapshot(), "/bin/candidates/selected_marker")
    created = [m for m in sent if m["type"] == "LabelMessage"]
    assert len(created) == 1 and created[0]["props"]["depth_test"] is False  # made once, then moved


def test_the_approach_arrow_stops_short_of_the_grasp(served):
    view = served.connect("ana")
    assert view.grasps is not None and view.state.selected is not None and view.prediction.arrow is not None
    centre = view.grasps.candidates.center_m[view.state.selected].astype(np.float64)
    tips, ends = (np.asarray(view.prediction.arrow.points, np.float64)[:, i] for i in (0, 1))
    np.testing.assert_allclose(ends - centre, ARROW_GAP * (tips - centre), atol=1e-6)
    assert np.linalg.norm(ends - centre, axis=1).min() > 0.01  # a gap of centimetres, not touching


def test_the_gripper_can_be_hidden_and_is_see_through(served):
    view = served.connect("ana")
    assert view.gripper.frame.visible and view.gripper.left.opacity is not None and view.gripper.left.opacity < 0.5
    view.set_show_gripper(False)
    assert not view.gripper.frame.visible
    assert view.candidates.marker is not None and view.candidates.marker.visible  # the selection stays marked
