"""Robot pick attempts (the ``picks`` table): recording, importing a pick log, listing, edits, statistics.

Every attempt that gives a label appends one label event of source ``robot`` (see
:mod:`store.db.picks_sql`, the SQL of these methods; the log format is :mod:`store.picklog`).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from typing import Any

from store.candidates import Candidates
from store.db import picks_sql
from store.db.candidates import candidate_upsert
from store.db.connection import utc_now
from store.db.core import StoreCore, where_equal
from store.db.errors import LabelError, NotFoundError
from store.db.records import NewPick, PickAttempt, PickRecord
from store.db.scenes import scene_row, upsert_scene
from store.operators import operator_problem
from store.scene import Scene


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

    def import_picks(
        self,
        scenes: Sequence[Scene],
        candidates: Sequence[Candidates],
        pick_candidates: Sequence[Candidates],
        picks: Sequence[NewPick],
    ) -> tuple[int, int, int]:
        """Store a pick log in one transaction: the ``scenes`` not yet known with their sampled
        ``candidates``, the ``pick_candidates`` made from logged poses (source ``pick``), the
        ``picks`` and their robot label events (:mod:`store.db.picks_sql`). All or nothing; returns
        (attempts inserted, duplicates: attempts stored already, inserted ones on a stored candidate)."""
        rows = [scene_row(s) for s in scenes]
        writes = [candidate_upsert(c) for c in candidates if len(c)]
        writes += [candidate_upsert(c, "pick") for c in pick_candidates if len(c)]

        def insert(conn: sqlite3.Connection) -> tuple[int, int, int]:
            for row in rows:
                upsert_scene(conn, row)
            for upsert in writes:
                upsert(conn)
            known = conn.execute(
                "SELECT count(*) FROM candidates WHERE id IN (SELECT value FROM json_each(?))",
                (json.dumps(sorted({p.candidate_id for p in picks})),),
            ).fetchone()[0]
            if known != len({p.candidate_id for p in picks}):
                raise NotFoundError(f"import_picks: an attempt's candidate is not in {self.path}")
            return picks_sql.insert_picks(conn, picks)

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
