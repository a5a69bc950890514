"""The Label tab's smaller promises: a typed operator name is used only once committed and the
panel says which name labels go under; "this session" counts decisions; the rate waits for enough
labels; the recent list holds only current labels."""

from __future__ import annotations

from annotator.session import RATE_MIN_LABELS


def test_a_typed_name_is_used_only_once_committed(served):
    view = served.connect("ana")
    view.gui.operator.value = "anaf"  # typed in the field (the page sends each keystroke)
    view.gui.show_operator()
    assert view.session.operator == "ana"
    status = view.gui.operator_status.content
    assert status.startswith("labelling as **ana**") and "typed anaf" in status
    view.label("feasible")
    assert served.store.events()[-1].operator == "ana"
    view.set_operator(view.gui.operator.value)  # Enter in the field, or 'Use name'
    assert view.session.operator == "anaf"
    assert view.gui.operator_status.content == "labelling as **anaf**"


def test_this_session_counts_decisions_and_the_rate_waits(served):
    view = served.connect("ana")
    view.label("feasible")
    view.label("skip")
    first = view.session.recent[-1]
    view.relabel(len(view.session.recent) - 1, "infeasible")  # the first candidate again
    view.next()
    view.label("feasible")
    view.undo()
    assert len(served.store.events()) == 5  # feasible, skip, infeasible, feasible, its undo
    view.gui.update_panel()
    summary = view.gui.summary.content
    assert "1 label + 1 skip this session" in summary, summary
    assert "/ h" not in summary and f"rate after {RATE_MIN_LABELS} labels" in summary
    rows = [h.label for h in view.gui.recent if h.visible]
    assert [r.split()[0] for r in rows] == ["infeasible", "skip"], rows  # current labels only
    assert rows[0].split()[1] == f"{first.candidate_id & 0xFFFFFFFFFFFFFFFF:016x}"[:8]


def test_the_recent_list_shows_a_candidate_once(served):
    view = served.connect("ana")
    first = view.state.selected
    view.label("feasible")
    view.label("skip")
    view.select(first)
    view.label("infeasible")  # labelled again: its earlier row goes
    rows = [h.label for h in view.gui.recent if h.visible]
    assert [r.split()[0] for r in rows] == ["infeasible", "skip"], rows
