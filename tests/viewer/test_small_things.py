"""Small things users expect (issue 14, item 8): go to, note, help, guide, broken scenes, hints."""

from __future__ import annotations

import dataclasses

from annotator.catalog import SceneEntry
from bench.fake_browser import wait_for_views
from store.candidates import id_to_hex
from tests.annotator.synthetic import box_scene
from tests.viewer.recording_browser import RecordingBrowser, markup_strings


def test_go_to_opens_a_candidate_by_id_in_any_scene(served):
    view = served.connect("ana")
    served.app.catalog.get(1)
    other = served.app.catalog.get(1).candidates.ids[5]
    assert view.go_to(id_to_hex(int(other)).upper()) == 5
    assert view.state.scene_index == 1 and view.state.selected == 5
    assert view.go_to("not-an-id") is None and view.state.status.startswith("Go to")
    assert view.go_to("0123456789abcdef") is None and "none of the served scenes" in view.state.status
    assert view.state.selected == 5


def test_a_note_goes_with_the_next_label_only(served):
    view = served.connect("ana")
    view.gui.note.value = "  jaw on the bin edge "
    view.label("infeasible")
    view.label("feasible")
    assert [e.note for e in served.store.events()] == ["jaw on the bin edge", None]
    assert view.gui.note.value == ""


def test_key_h_shows_the_hotkeys(served):
    view = served.connect("ana")
    assert "help" in view.gui.commands and view.app.config.hotkeys.help == "H"
    view.show_help()
    text = view.gui.help_markdown()
    assert "| **F** | feasible" in text and "| **H** |" in text
    view.help_modal.close()


def test_a_guide_is_a_tab_with_its_html_shown_as_text(served):
    served.app.config = dataclasses.replace(served.app.config, guide="# Rules\n\n**feasible**: <b onclick=x>both</b>")
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    wait_for_views(served.app, 1)
    guide = [s for s in markup_strings(browser.snapshot()) if "# Rules" in s]
    assert guide and "<b" not in guide[0] and "&lt;b onclick=x&gt;" in guide[0] and "**feasible**" in guide[0]


def test_next_scene_with_work_skips_and_lists_broken_scenes(make_served, tmp_path):
    broken = SceneEntry("broken.tiff", path=tmp_path / "missing.tiff")
    served = make_served(scenes=1, extra_entries=(broken, SceneEntry("box-again", scene=box_scene(7))))
    view = served.connect("ana")
    view.open_next_scene()  # broken.tiff fails once; the next one with work opens
    assert view.state.scene_index == 2
    view.open_next_scene()
    assert view.state.scene_index == 0  # broken.tiff is not tried again
    assert "cannot load" in view.gui.scene_table.content
