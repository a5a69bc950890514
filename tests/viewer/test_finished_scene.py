"""A finished scene says so and offers the next scene with work; N moves there, F / X / S say why
they label nothing."""

from __future__ import annotations


def _finish(view) -> None:
    """Label every candidate of the view's open scene."""
    for _ in range(len(view.grasps.candidates.ids)):
        if view.session.selected is None:
            break
        view.label("infeasible")


def test_a_finished_scene_offers_the_next_scene_with_work_and_n_opens_it(served):
    a = served.connect("ana")
    _finish(a)
    assert a.session.scene_finished and a.state.selected is None
    assert a.gui.finished.visible and a.gui.next_scene.visible
    assert "Scene finished" in a.gui.finished.content and "2. box\\-1" in a.gui.finished.content
    assert a.state.status.startswith("Scene finished: N for the next scene with work (2. box-1)")
    a.state.status = ""
    a.label("feasible")  # nothing to label: it says so
    assert a.state.status == "Scene finished: N for the next scene with work (2. box-1)"
    a.next()  # N: the next scene with work
    assert a.state.scene_index == 1 and a.state.selected is not None
    assert not a.gui.finished.visible and not a.gui.next_scene.visible


def test_a_tab_opening_on_a_finished_scene_is_told_so(served):
    a = served.connect("ana")
    _finish(a)
    b = served.connect("ben")  # opens the first scene, where nothing is left
    assert b.state.scene_index == 0 and b.state.selected is None
    b.gui.update_panel()
    assert b.gui.finished.visible and b.gui.next_scene.visible
    b.label("skip")
    assert b.state.status.startswith("Scene finished: N for the next scene")
    b.open_next_scene()
    assert b.state.scene_index == 1


def test_the_last_scene_finished_says_every_scene_is_done(make_served):
    served = make_served(scenes=1)
    a = served.connect("ana")
    _finish(a)
    assert a.gui.finished.visible and not a.gui.next_scene.visible
    assert "every scene's candidates are labelled" in a.gui.finished.content
    a.next()
    assert a.state.status.startswith("All done")
