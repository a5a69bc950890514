"""A key press's panel leaves in a websocket frame of its own, before its 3D updates: viser's page
applies a GUI-only frame on arrival and holds one with scene messages until its next render."""

from __future__ import annotations

import time

from bench.fake_browser import wait_for_views
from tests.viewer.recording_browser import RecordingBrowser
from viewer.panel_first import send_separately

SCENE_TYPES = ("SceneNodeUpdateMessage", "SetPositionMessage", "SetOrientationMessage", "SetCameraPositionMessage")


def _wait_for(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.02)


def _shows_id(frame: list[dict], hex_id: str) -> bool:
    return any(m.get("type") == "GuiUpdateMessage" and hex_id in str(m.get("updates", "")) for m in frame)


def test_the_next_candidates_panel_comes_in_a_frame_without_scene_messages(served):
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    (view,) = wait_for_views(served.app, 1)
    time.sleep(0.3)  # the first scene has gone out
    before = len(browser.frames_snapshot())
    view.label("feasible")
    assert view.grasps is not None and view.state.selected is not None
    hex_id = f"{int(view.grasps.candidates.ids[view.state.selected]) & 0xFFFFFFFFFFFFFFFF:016x}"
    _wait_for(
        lambda: any(
            m.get("name") == "/bin/candidates/selected_marker" for f in browser.frames_snapshot()[before:] for m in f
        )
    )
    frames = browser.frames_snapshot()[before:]
    panel = next(i for i, f in enumerate(frames) if _shows_id(f, hex_id))
    assert not any(m.get("type") in SCENE_TYPES for m in frames[panel])  # applied by the page on arrival
    scene = next(i for i, f in enumerate(frames) if any(m.get("name") == "/bin/candidates/selected_marker" for m in f))
    assert scene > panel  # the highlight follows in a later frame


def test_send_separately_reads_the_buffer_of_the_locked_viser(served):
    view = served.connect("ana")
    view.gui.note.value = "queued, not yet sent"
    assert send_separately(view.client, wait_s=10.0)  # False: viser's message buffer changed under it


def test_labels_of_another_tab_recolour_with_this_tabs_own_next_3d_update(served, monkeypatch):
    import viewer.client_view

    monkeypatch.setattr(viewer.client_view, "RECOLOUR_QUIET_S", 60.0)  # no quiet-time recolour in this test
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    (a,) = wait_for_views(served.app, 1)
    b = served.connect("ben")
    start = len(browser.frames_snapshot())
    b.label("feasible")  # ana's panel counts it at once; her colours wait for her own next update
    _wait_for(lambda: "ben" in a.gui.operators_table.content)
    assert "ben" in a.gui.operators_table.content
    before = len(browser.frames_snapshot())
    a.next()

    def recoloured(frame: list[dict]) -> bool:
        return any(m.get("name") == "/bin/candidates/jaws" and m.get("type") == "SceneNodeUpdateMessage" for m in frame)

    def marked(frame: list[dict]) -> bool:
        return any(m.get("name") == "/bin/candidates/selected_marker" for m in frame)

    _wait_for(lambda: any(recoloured(f) for f in browser.frames_snapshot()[before:]))
    frames = browser.frames_snapshot()
    assert not any(recoloured(f) for f in frames[start:before])  # no scene message between her key presses
    own = next(i for i, f in enumerate(frames[before:]) if marked(f))
    colours = next(i for i, f in enumerate(frames[before:]) if recoloured(f))
    assert colours > own  # the recolour followed ana's own 3D update, in a frame after its highlight
