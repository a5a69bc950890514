"""Names are data, never markup: HTML in a scene or operator name reaches the page only as text."""

from __future__ import annotations

import time

from annotator.catalog import SceneEntry
from bench.fake_browser import wait_for_views
from tests.annotator.synthetic import box_scene
from tests.viewer.recording_browser import RecordingBrowser, markup_strings, text_strings
from viewer.keyboard import keyboard_html

SCENE = '<iframe srcdoc="<script>parent.x=1</script>">.tif'
OPERATOR = "<img src=x onerror=alert(1)>"


def _wait_for(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.05)


def test_html_in_scene_and_operator_names_is_sent_as_text(make_served):
    served = make_served(extra_entries=(SceneEntry(SCENE, scene=box_scene(5)),))
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    (view,) = wait_for_views(served.app, 1)
    # an operator name an older binpick (or a hand-edited database) let in, bypassing today's rule
    served.store._conn.execute(
        "INSERT INTO label_events (candidate_id, label, operator, created_at, source)"
        " SELECT id, 'feasible', ?, '2026-12-14T01:17:11.123Z', 'import' FROM candidates LIMIT 1",
        (OPERATOR,),
    )
    served.store._conn.commit()
    served.app.book.refresh_all()
    view.open_scene(2)  # the scene with the HTML name: its row is marked in the Scenes table
    view.refresh_labels()
    _wait_for(lambda: any("&lt;img" in s for s in markup_strings(browser.snapshot())))
    messages = browser.snapshot()
    own = keyboard_html(served.app.config.hotkeys)  # the app's own page script (viewer.keyboard), no name in it
    markup = [s for s in markup_strings(messages) if s != own]
    assert markup, "no markdown reached the page"
    for s in markup:
        assert "<iframe" not in s and "<script" not in s and "<img" not in s, s
    joined = "\n".join(markup)
    assert "&lt;iframe" in joined and "&lt;img" in joined
    # the names do arrive, as text: the scene list is a dropdown of plain strings
    assert any(SCENE in s for s in text_strings(messages) if s not in markup)
