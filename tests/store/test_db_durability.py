"""Durability and concurrency across processes: SIGKILL mid-burst, four writers at once."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from store.db import LabelStore
from tests.store.db_helpers import seeded

ROOT = Path(__file__).resolve().parents[2]


def writer(db: Path, operator: str, count: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tests.store.db_writer", str(db), operator, str(count)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.fixture
def db(tmp_path) -> Path:
    path = tmp_path / "labels.db"
    with LabelStore.open(path) as store:
        seeded(store, 2, 50)
    return path


def test_sigkill_mid_burst_keeps_every_acknowledged_label(db):
    child = writer(db, "ana", 0)
    assert child.stdout is not None
    acknowledged = []
    while len(acknowledged) < 300:
        line = child.stdout.readline()
        assert line, child.stderr.read() if child.stderr else "writer died"
        acknowledged.append(line)
    os.kill(child.pid, signal.SIGKILL)
    acknowledged += child.stdout.readlines()  # everything acknowledged before the kill
    assert child.wait() == -signal.SIGKILL
    acked = {tuple(map(int, line.split())) for line in acknowledged if line.endswith("\n")}
    with LabelStore.open(db, create=False) as store:
        assert store.integrity_check() == "ok"
        stored = {(e.id, e.candidate_id) for e in store.events()}
        assert acked <= stored
        assert len(stored) - len(acked) <= 1  # at most the commit that was in flight
        assert store.stats()["label_events"]["total"] == len(stored)


@pytest.mark.slow
def test_four_concurrent_writers_leave_exactly_4000_events(db):
    children = [writer(db, f"op{k}", 1000) for k in range(4)]
    results = [child.communicate(timeout=240) for child in children]
    for child, (out, err) in zip(children, results, strict=True):
        assert child.returncode == 0, err
        assert err == ""
        assert len(out.splitlines()) == 1000
    with LabelStore.open(db, create=False) as store:
        assert store.integrity_check() == "ok"
        stats = store.stats()
        assert stats["label_events"]["total"] == 4000
        assert stats["label_events"]["by_operator"] == {f"op{k}": 1000 for k in range(4)}
        notes = {e.note for e in store.events()}
        assert notes == {f"op{k}-{i}" for k in range(4) for i in range(1000)}


def test_several_processes_creating_one_new_database_at_once(tmp_path):
    path = tmp_path / "fresh.db"
    code = "import sys; from store.db import LabelStore; LabelStore.open(sys.argv[1]).close()"
    children = [
        subprocess.Popen([sys.executable, "-c", code, str(path)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    for child in children:
        _, err = child.communicate(timeout=60)
        assert child.returncode == 0, err
    with LabelStore.open(path, create=False) as store:
        count = store.db.execute("SELECT count(*) FROM _sqlite_migrations").fetchone()[0]
        assert count == store.latest_schema_version()


def test_a_store_is_safe_to_share_between_threads(db):
    from concurrent.futures import ThreadPoolExecutor

    with LabelStore.open(db) as store:
        ids = [int(i) for i in store.db.execute("SELECT id FROM candidates").fetchall() for i in i]

        def label(k: int) -> int:
            return store.append_label(ids[k % len(ids)], "feasible", f"t{k % 4}").id

        with ThreadPoolExecutor(8) as pool:
            event_ids = list(pool.map(label, range(200)))
        assert len(set(event_ids)) == 200 == store.stats()["label_events"]["total"]


def _hold_write_lock(path: Path, seconds: float, releasing=None):
    """Hold the database's write lock for ``seconds`` in a thread; ``releasing`` (an Event) is set
    just before the lock is given up."""
    import sqlite3
    import threading

    locked = threading.Event()

    def hold() -> None:
        conn = sqlite3.connect(path, isolation_level=None)
        conn.execute("BEGIN IMMEDIATE")
        locked.set()
        time.sleep(seconds)
        if releasing is not None:
            releasing.set()
        conn.execute("COMMIT")
        conn.close()

    thread = threading.Thread(target=hold)
    thread.start()
    locked.wait()
    return thread


def test_a_writer_waits_for_a_long_transaction_instead_of_failing(db):
    with LabelStore.open(db) as store:
        candidate = store.db.execute("SELECT id FROM candidates LIMIT 1").fetchone()[0]
        releasing = threading.Event()
        holder = _hold_write_lock(db, 0.5, releasing)
        assert store.stats()["label_events"]["total"] == 0  # readers do not wait for the writer
        event = store.append_label(candidate, "feasible", "ana")
        # the write went through only once the other transaction was giving up its lock (an
        # ordering of events, not a duration: it holds however slow the machine is)
        assert releasing.is_set()
        holder.join()
        assert store.event(event.id) == event
        assert store.current_labels(operator="ana") == {candidate: "feasible"}


def test_a_lock_held_beyond_the_patience_is_one_clear_error(db):
    from store.db import StoreBusyError, WritePatience

    with LabelStore.open(db, patience=WritePatience(0.2)) as store:
        candidate = store.db.execute("SELECT id FROM candidates LIMIT 1").fetchone()[0]
        holder = _hold_write_lock(db, 1.0)
        with pytest.raises(StoreBusyError, match="write lock") as info:
            store.append_label(candidate, "feasible", "ana")
        holder.join()
        assert "\n" not in str(info.value) and store.events() == []


def test_a_stores_patience_can_be_changed_and_is_checked(db):
    from store.db import StoreBusyError, WritePatience
    from store.errors import ConfigError

    with LabelStore.open(db) as store:
        candidate = store.db.execute("SELECT id FROM candidates LIMIT 1").fetchone()[0]
        with pytest.raises(ConfigError, match="patience"):
            store.patience = 0.2  # type: ignore[assignment]
        store.patience = WritePatience(0.1)
        holder = _hold_write_lock(db, 1.0)
        with pytest.raises(StoreBusyError, match=r"0\.1 s"):
            store.append_label(candidate, "feasible", "ana")
        holder.join()
        assert store.append_label(candidate, "feasible", "ana").label == "feasible"
