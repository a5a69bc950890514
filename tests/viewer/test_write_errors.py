"""A failed write reaches the operator: a notification, the candidate still selected and unlabelled,
a log line, every earlier label kept, and the app labelling again once the disk has room."""

from __future__ import annotations

import logging

from annotator.queue import NONE
from store.db import connection


def _limit_pages(store, pages: int | None) -> None:
    with store._lock:
        if pages is None:
            store._conn.execute("PRAGMA max_page_count = 1073741823")
        else:
            store._conn.execute(f"PRAGMA max_page_count = {pages}")


def test_a_full_disk_during_a_label_is_shown_and_loses_nothing(served, caplog):
    view = served.connect("ana")
    a, b = (int(i) for i in view.session.queue[:2])
    view.label("feasible")
    kept = len(served.store.events())
    with served.store._lock:
        pages = served.store._conn.execute("PRAGMA page_count").fetchone()[0]
    _limit_pages(served.store, pages)  # SQLite's stand-in for a full disk
    caplog.set_level(logging.ERROR, logger="binpick.app")
    for _ in range(2000):  # fill the last free space on the pages the file has, also where b's rows go
        view.select(a)
        view.label("infeasible")
        full_a = view.state.status.startswith("Label not saved")
        view.select(b)
        view.label("feasible")
        if full_a and view.state.status.startswith("Label not saved"):
            break
    assert "disk is full" in view.state.status
    written = len(served.store.events())
    before = int(view.session.labels.codes[b])  # unlabelled, unless a fill label of b got in
    view.state.status = ""
    view.select(b)
    view.label("feasible")  # the very write that failed last: it fails again
    assert view.state.status.startswith("Label not saved") and "disk is full" in view.state.status
    assert view.state.selected == b and view.session.labels.codes[b] == before
    assert "disk is full" in caplog.text
    assert len(served.store.events()) == written >= kept  # nothing lost, nothing half-written
    assert served.store.integrity_check() == "ok"
    _limit_pages(served.store, None)
    view.label("feasible")  # the app kept running
    assert view.state.selected != b and len(served.store.events()) == written + 1


def test_a_lock_held_past_the_timeout_is_shown(served, monkeypatch):
    import sqlite3

    view = served.connect("ana")
    first = view.state.selected
    monkeypatch.setattr(connection, "WRITE_PATIENCE_S", 0.3)
    blocker = sqlite3.connect(served.db_path, isolation_level=None)
    blocker.execute("BEGIN IMMEDIATE")  # another process holds the write lock
    try:
        view.label("feasible")
        assert view.state.status.startswith("Label not saved") and "write lock" in view.state.status
        assert view.state.selected == first and view.session.labels.codes[first] == NONE
    finally:
        blocker.execute("ROLLBACK")
        blocker.close()
    view.label("feasible")
    assert [e.label for e in served.store.events()] == ["feasible"]
