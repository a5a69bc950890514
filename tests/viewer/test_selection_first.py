"""A label's highlight and gripper leave in a websocket frame before the recolouring of every shown
rectangle (issue 36): the page applies a frame with scene messages at its next render, and the frame
that applies new colours for every rectangle is the slow one, so the selection does not wait for it."""

from __future__ import annotations

import time

from annotator.queue import INFEASIBLE
from bench.fake_browser import wait_for_views
from tests.viewer.recording_browser import RecordingBrowser
from viewer.candidate_overlay import LABEL_COLORS

SELECTION = ("/bin/candidates/selected", "/bin/candidates/selected_marker")
RECTANGLES = ("/bin/candidates/jaws", "/bin/candidates/sides")


def _wait_for(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.02)


def _names(frame: list[dict]) -> set[str]:
    return {str(m.get("name")) for m in frame if m.get("type") == "SceneNodeUpdateMessage"}


def _frames_after_a_label(served, action: str) -> list[list[dict]]:
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    (view,) = wait_for_views(served.app, 1)
    time.sleep(0.3)  # the first scene has gone out
    if action == "undo":
        view.label("feasible")
        time.sleep(0.3)
    before = len(browser.frames_snapshot())
    view.undo() if action == "undo" else view.label(action)
    _wait_for(lambda: any(set(RECTANGLES) <= _names(f) for f in browser.frames_snapshot()[before:]))
    return browser.frames_snapshot()[before:]


def _check_selection_before_colours(frames: list[list[dict]]) -> None:
    moved = [i for i, f in enumerate(frames) if _names(f) & set(SELECTION)]
    recoloured = [i for i, f in enumerate(frames) if _names(f) & set(RECTANGLES)]
    assert moved and recoloured
    assert not any(_names(frames[i]) & set(RECTANGLES) for i in moved)  # the selection's frame: no colours
    assert moved[0] < recoloured[0]  # the highlight leaves first, the colours follow


def test_a_label_sends_the_selection_in_a_frame_before_the_rectangles_colours(served):
    _check_selection_before_colours(_frames_after_a_label(served, "feasible"))


def test_an_undo_sends_the_selection_in_a_frame_before_the_rectangles_colours(served):
    _check_selection_before_colours(_frames_after_a_label(served, "undo"))


def test_the_colours_still_follow_each_label(served):
    view = served.connect("ana")
    first = view.state.selected
    view.label("infeasible")
    jaws = view.client.scene.get_handle_by_name("/bin/candidates/jaws")
    assert jaws is not None and tuple(jaws.colors[2 * first, 0]) == LABEL_COLORS[INFEASIBLE]
