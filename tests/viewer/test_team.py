"""Labelling as a team: undo per tab, an operator name before any label (issue 14)."""

from __future__ import annotations

import json
import time

from annotator.queue import FEASIBLE, NONE
from store.candidates import id_to_hex
from store.db import LabelStore
from viewer.candidate_overlay import LABEL_COLORS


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


def _wait_for(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_an_import_while_serving_is_seen_by_the_app(served, tmp_path):
    view = served.connect("ana")
    target = int(view.session.queue[3])
    line = {"candidate": id_to_hex(int(view.grasps.candidates.ids[target])), "label": "feasible", "operator": "dora"}
    path = tmp_path / "import.jsonl"
    path.write_text(json.dumps(line) + "\n")
    with LabelStore.open(served.db_path) as other:  # as `binpick db import-labels` in another process
        other.import_labels(path)
    assert _wait_for(lambda: view.session.labels.codes[target] == FEASIBLE)
    jaws = view.client.scene.get_handle_by_name("/bin/candidates/jaws")
    assert _wait_for(
        lambda: (
            tuple(view.client.scene.get_handle_by_name("/bin/candidates/jaws").colors[2 * target, 0])
            == LABEL_COLORS[FEASIBLE]
        )
    )
    # the panel follows the colours (one refresh, colours first): wait for it too
    assert jaws is not None and _wait_for(lambda: "dora" in view.gui.operators_table.content)


def test_a_second_server_process_never_gets_the_candidate_a_tab_shows(served):
    view = served.connect("ana")
    shown = int(view.grasps.candidates.ids[view.state.selected])
    with LabelStore.open(served.db_path) as other:
        ids = view.grasps.candidates.ids[view.session.queue]
        got = other.claim(ids.tolist(), "other-server:0")
        assert got is not None and got != shown
        view.label("feasible")  # ana's next one is neither hers before nor the other server's
        assert int(view.grasps.candidates.ids[view.state.selected]) not in (shown, got)


def test_a_closed_tab_gives_its_lease_back(served):
    view = served.connect("ana")
    assert served.store.leases() == {int(view.grasps.candidates.ids[view.state.selected]): view.holder}
    served.browsers.pop().close()
    assert _wait_for(lambda: served.store.leases() == {})
