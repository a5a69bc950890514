"""Labelling as a team: undo per tab, an operator name before any label (issue 14)."""

from __future__ import annotations

from annotator.queue import NONE


def test_an_empty_operator_field_blocks_labelling_with_a_prompt(served):
    view = served.connect("ana")
    view.set_operator("")
    first = view.state.selected
    view.label("feasible")
    assert served.store.events() == []
    assert view.state.selected == first and view.session.labels.codes[first] == NONE
    assert view.state.status.startswith("Label not saved: enter your name")
    assert "Enter your name" in view.gui.summary.content
    view.set_operator("ana")
    view.label("feasible")
    assert [e.operator for e in served.store.events()] == ["ana"]


def test_a_tab_without_a_name_given_by_the_server_must_enter_one(served):
    view = served.connect()
    view.set_operator("")
    view.undo()
    assert view.state.status.startswith("Cannot undo: enter your name") and served.store.events() == []


def test_two_tabs_with_one_name_undo_only_their_own_events(served):
    a, b = served.connect("cara"), served.connect("cara")
    b.select(a.state.selected)
    head = a.state.selected
    a.label("feasible")
    b.label("infeasible")  # the same candidate, the same name, another tab
    a.undo()
    events = served.store.events()
    assert [(e.label, e.undoes_event_id) for e in events] == [
        ("feasible", None),
        ("infeasible", None),
        ("undo", events[0].id),
    ]
    cid = int(a.grasps.candidates.ids[head])
    assert served.store.current_labels()[cid] == "infeasible"  # b's label stands
    assert a.state.selected == head
    a.undo()
    assert a.state.status.startswith("Nothing to undo")
    b.undo()
    assert served.store.events()[-1].undoes_event_id == events[1].id
    assert cid not in served.store.current_labels()


def test_undo_never_reaches_another_persons_event(served):
    a, b = served.connect("ana"), served.connect("ben")
    b.label("feasible")
    a.undo()
    assert a.state.status.startswith("Nothing to undo") and len(served.store.events()) == 1
