"""A failed write reaches the operator: a notification, the candidate still selected and unlabelled,
a log line, every earlier label kept, and the app labelling again once the disk has room."""

from __future__ import annotations

import logging
import subprocess
import sys
import time

import pytest

from annotator.queue import NONE
from bench.fake_browser import wait_for_views
from store.db import BATCH_PATIENCE, OPERATOR_PATIENCE, LabelStore, StoreBusyError, WritePatience
from store.errors import ConfigError
from tests.viewer.recording_browser import RecordingBrowser
from viewer.app import AppConfig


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


def _hold_write_lock(db_path) -> subprocess.Popen:
    """Another process holding ``db_path``'s write lock until its stdin closes."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(db_path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
    return holder


def _release(holder: subprocess.Popen) -> None:
    assert holder.stdin is not None
    holder.stdin.close()
    holder.wait(timeout=30)


HOLD_LOCK = """
import sqlite3, sys
conn = sqlite3.connect(sys.argv[1], isolation_level=None)
conn.execute("BEGIN IMMEDIATE")
print("locked", flush=True)
sys.stdin.read()
conn.execute("ROLLBACK")
"""


def test_the_app_writes_with_the_operators_patience_and_the_command_line_with_the_batch_one(served, tmp_path):
    assert AppConfig().write_patience == OPERATOR_PATIENCE
    assert served.store.patience == OPERATOR_PATIENCE
    assert OPERATOR_PATIENCE.seconds < BATCH_PATIENCE.seconds
    with LabelStore.open(tmp_path / "batch.db") as batch:
        assert batch.patience == BATCH_PATIENCE


def test_a_label_that_meets_a_held_write_lock_is_refused_with_a_notification_while_the_lock_is_held(served):
    browser = RecordingBrowser(served.server.get_port())
    served.browsers.append(browser)
    (view,) = wait_for_views(served.app, 1)
    view.set_operator("ana")
    first = view.state.selected
    assert view.grasps is not None and first is not None
    first_id = int(view.grasps.candidates.ids[first])
    holder = _hold_write_lock(served.db_path)  # another process, e.g. a long `db import-labels`
    try:
        view.label("feasible")
        # the operator is told while the other process still holds the lock (an ordering, not a
        # duration): the app gave up after its own patience, not the batch writers' minute
        assert holder.poll() is None
        assert view.state.status.startswith("Label not saved") and "write lock" in view.state.status
        assert view.state.selected == first and view.session.labels.codes[first] == NONE
        _wait_for(lambda: _notifications(browser, "Label not saved"))
        assert "write lock" in _notifications(browser, "Label not saved")[0]
    finally:
        _release(holder)
    assert served.store.events() == []  # nothing was written
    view.label("feasible")  # the lock is free again: the same key press works
    assert [(e.candidate_id, e.label) for e in served.store.events()] == [(first_id, "feasible")]
    assert view.state.selected != first


def test_a_scene_that_meets_a_held_write_lock_is_not_marked_broken(served):
    holder = _hold_write_lock(served.db_path)
    try:
        with pytest.raises(StoreBusyError):
            served.app.catalog.get(1)  # registering its candidates needs the write lock
    finally:
        _release(holder)
    assert 1 not in served.app.catalog.errors
    assert len(served.app.catalog.get(1)) > 0


def test_write_patience_is_a_positive_finite_number_of_seconds():
    for bad in (0.0, -1.0, float("nan"), float("inf"), "3", True):
        with pytest.raises(ConfigError, match=r"WritePatience\.seconds"):
            WritePatience(bad)  # type: ignore[arg-type]
    assert WritePatience(2).seconds == 2


def _notifications(browser: RecordingBrowser, title: str) -> list[str]:
    """Bodies of the notifications titled ``title`` that reached the page."""
    return [
        m["props"]["body"]
        for m in browser.snapshot()
        if m.get("type") == "NotificationShowMessage" and m.get("props", {}).get("title") == title
    ]


def _wait_for(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.02)
