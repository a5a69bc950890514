"""The shared "anyone" queue splits the work: no candidate is labelled twice, in one process or two."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from tests.annotator.team_worker import N_CANDIDATES, label_until_done, open_session

ROOT = Path(__file__).resolve().parents[2]


def _twice(store) -> int:
    counts = Counter(e.candidate_id for e in store.events() if e.label != "undo")
    return sum(1 for n in counts.values() if n > 1)


def test_two_sessions_over_1000_queue_requests_label_nothing_twice(tmp_path):
    db = tmp_path / "labels.db"
    store_a, a = open_session(db, "ana", "tab-a")
    store_b, b = open_session(db, "ben", "tab-b")  # a second connection: as a second server
    assert a.selected != b.selected
    requests = 0
    while (a.selected is not None or b.selected is not None) and requests < 2 * N_CANDIDATES:
        for s in (a, b):
            if s.selected is not None:
                s.label("feasible")
                requests += 1
    assert requests == N_CANDIDATES and _twice(store_a) == 0
    assert len(store_a.current_labels()) == N_CANDIDATES
    store_a.close()
    store_b.close()


def test_two_server_processes_on_one_database_label_nothing_twice(tmp_path):
    db = tmp_path / "labels.db"
    store, mine = open_session(db, "ana", "proc-main")  # creates the database and the candidates
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    worker = [sys.executable, "-m", "tests.annotator.team_worker", str(db), "ben", str(tmp_path / "ready")]
    proc = subprocess.Popen(worker, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / "ready").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "the worker did not start"
        time.sleep(0.05)
    mine.book.refresh(mine.grasps.scene_id)
    mine.next()
    (tmp_path / "go").write_text("go")
    n_mine = label_until_done(mine, N_CANDIDATES)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0
    n_theirs = int(out.strip().splitlines()[-1])
    events = [e for e in store.events() if e.label != "undo"]
    assert n_mine > 0 and n_theirs > 0 and n_mine + n_theirs == len(events)
    assert _twice(store) == 0
    assert len(store.current_labels()) == N_CANDIDATES
    store.close()
