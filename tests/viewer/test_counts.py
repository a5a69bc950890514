"""One definition of every count: the app's Scenes tab and `binpick db stats` agree (README, *Counts*)."""

from __future__ import annotations

from annotator.progress import progress_summary


def test_the_app_and_db_stats_count_alike(served):
    a, b = served.connect("ana"), served.connect("ben")
    a.label("feasible")
    a.label("skip")
    a.label("infeasible")
    a.undo()  # an undone label counts nowhere
    b.label("infeasible")
    b.label("skip")
    head = int(a.session.queue[0])
    b.select(head)
    b.label("infeasible")  # disputed: labelled once, a label of each operator
    p = progress_summary(served.app.catalog, served.app.book, 100)
    stats = served.store.stats(target=100)
    assert p.total_labelled == stats["progress"]["labelled"] == stats["labelled_candidates"] == 2
    assert p.operators == stats["labelled_by_operator"] == {"ana": 1, "ben": 2}
    assert p.skips == stats["skipped_by_operator"] == {"ana": 1, "ben": 1}
    a.refresh_labels()
    assert "| ben | 2 | 1 |" in a.gui.operators_table.content and "| ana | 1 | 1 |" in a.gui.operators_table.content
