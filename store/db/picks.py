"""Robot pick attempts (the ``picks`` table): recording, importing a pick log, listing, edits, statistics.

Every attempt that gives a label appends one label event of source ``robot`` (see
:mod:`store.db.picks_sql`, the SQL of these methods; the log format is :mod:`store.picklog`).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from store.candidates import Candidates
from store.db import picks_sql
from store.db.candidates import candidate_upsert
from store.db.connection import utc_now
from store.db.core import StoreCore, where_equal
from store.db.errors import LabelError, NotFoundError
from store.db.records import NewPick, PickAttempt, PickRecord
from store.db.scenes import upsert_scene
from store.operators import operator_problem


@dataclass(frozen=True)
class PickBatch:
    """Part of a pick log for :meth:`PickMixin.import_picks`: ``scenes``, rows
    (:func:`store.db.scenes.scene_row`) of scenes not yet stored, with ``candidates``, their sampled
    candidates; ``made``: candidates made from logged poses (source ``pick``); ``picks``."""

    scenes: Sequence[tuple] = ()
    candidates: Sequence[Candidates] = ()
    made: Sequence[Candidates] = ()
    picks: Sequence[NewPick] = ()


def _insert_batch(conn: sqlite3.Connection, batch: PickBatch, path: object) -> tuple[int, int, int]:
    """One :class:`PickBatch` inside the caller's transaction: (inserted, duplicates, matched)."""
    for row in batch.scenes:
        upsert_scene(conn, row)
    writes = [candidate_upsert(c) for c in batch.candidates if len(c)]
    writes += [candidate_upsert(c, "pick") for c in batch.made if len(c)]
    for upsert in writes:
        upsert(conn)
    wanted = {p.candidate_id for p in batch.picks}
    known = conn.execute(
        "SELECT count(*) FROM candidates WHERE id IN (SELECT value FROM json_each(?))", (json.dumps(sorted(wanted)),)
    ).fetchone()[0]
    if known != len(wanted):
        raise NotFoundError(f"import_picks: an attempt's candidate is not in {path}")
    return picks_sql.insert_picks(conn, batch.picks)


class PickMixin(StoreCore):
    """:class:`store.db.LabelStore`'s robot pick attempts."""

    def add_pick(
        self,
        candidate_id: int,
        success: bool,
        model_version: str | None = None,
        failure_cause: str | None = None,
        notes: str | None = None,
        time: str | None = None,
    ) -> PickRecord:
        """Record one robot pick attempt of a candidate (``time``: ISO with zone; default now)."""
        from store.db.connection import parse_time

        try:
            created_at = parse_time(time) if time else utc_now()
        except ValueError as error:
            raise LabelError(f"time: {error}") from None
        values = (int(candidate_id), model_version, bool(success), failure_cause, created_at, notes)

        def insert(conn: sqlite3.Connection) -> int:
            self._require_candidate(conn, int(candidate_id))
            cursor = conn.execute(
                "INSERT INTO picks (candidate_id, model_version, success, failure_cause, created_at, notes)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                values,
            )
            return int(cursor.lastrowid or 0)

        return PickRecord(self._write(insert), *values)

    def picks(self, candidate_id: int | None = None) -> list[PickRecord]:
        """Robot pick attempts, oldest first, optionally of one candidate."""
        where, params = where_equal(("candidate_id", None if candidate_id is None else int(candidate_id)))
        rows = self._read(
            f"SELECT id, candidate_id, model_version, success, failure_cause, created_at, notes FROM picks {where}"
            " ORDER BY id",
            params,
        )
        return [PickRecord(r[0], r[1], r[2], bool(r[3]), r[4], r[5], r[6]) for r in rows]

    def import_picks(self, batches: Callable[[], Iterable[PickBatch]]) -> tuple[int, int, int]:
        """Store a pick log in one transaction, batch by batch as ``batches()`` yields them (a log
        is streamed: one batch at a time in memory; called again from the start when the
        transaction is retried): per batch the scenes not yet known with their sampled
        candidates, the candidates made from logged poses (source ``pick``), the picks and their
        robot label events (:mod:`store.db.picks_sql`). All or nothing: an exception from the
        batches (a bad line found late) rolls every batch back. Returns (attempts inserted,
        duplicates: attempts stored already, inserted ones on a stored candidate)."""

        def insert(conn: sqlite3.Connection) -> tuple[int, int, int]:
            inserted = duplicates = matched = 0
            for batch in batches():
                counts = _insert_batch(conn, batch, self.path)
                inserted, duplicates, matched = inserted + counts[0], duplicates + counts[1], matched + counts[2]
            return inserted, duplicates, matched

        return self._write(insert)

    def pick_attempts(
        self,
        *,
        outcome: str | None = None,
        cause: str | None = None,
        model_version: str | None = None,
        scene_id: str | None = None,
    ) -> list[PickAttempt]:
        """Imported (and recorded) pick attempts, oldest first, filtered (:func:`store.db.picks_sql.select_attempts`)."""
        with self._lock:
            return picks_sql.select_attempts(
                self._conn, outcome=outcome, cause=cause, model_version=model_version, scene_id=scene_id
            )

    def pick_attempt(self, pick_id: int) -> PickAttempt:
        """The attempt ``pick_id``; raises :class:`NotFoundError`."""
        with self._lock:
            found = picks_sql.select_attempts(self._conn, pick_id=int(pick_id))
        if not found:
            raise NotFoundError(f"pick {pick_id} is not in {self.path}")
        return found[0]

    def set_pick_cause(self, pick_id: int, cause: str | None, operator: str) -> PickAttempt:
        """Set or correct the failure cause of attempt ``pick_id`` (by ``operator``); the robot's
        label of its grasp follows (undone and appended anew when it changes). A success has no cause."""
        problem = operator_problem(operator, "human")
        if problem:
            raise LabelError(f"operator {problem}")
        cause = cause.strip() if cause and cause.strip() else None
        attempt = self.pick_attempt(pick_id)
        if attempt.success and cause is not None:
            raise LabelError(f"pick {pick_id}: a successful pick has no failure cause")
        return self._write(lambda conn: picks_sql.set_cause(conn, int(pick_id), cause, operator.strip(), utc_now()))

    def set_pick_note(self, pick_id: int, note: str | None) -> PickAttempt:
        """Replace the note of attempt ``pick_id`` (None or blank: no note)."""
        self.pick_attempt(pick_id)
        note = note.strip() if note and note.strip() else None
        self._write(lambda conn: conn.execute("UPDATE picks SET notes = ? WHERE id = ?", (note, int(pick_id))))
        return self.pick_attempt(pick_id)

    def pick_stats(self) -> dict[str, Any]:
        """Success rates of the attempts (:func:`store.db.picks_sql.stats`)."""
        with self._lock:
            return picks_sql.stats(self._conn)

    def robot_agreement(self) -> dict[str, Any]:
        """Operators against the robot on the same candidates (:func:`store.db.picks_sql.robot_agreement`)."""
        with self._lock:
            return picks_sql.robot_agreement(self._conn)
