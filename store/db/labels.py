"""Appending label events and undoing them (the append-only ``label_events`` table).

An undo is itself an appended event (label ``undo``, ``undoes_event_id`` naming the cancelled
event); nothing is ever updated or deleted. Reading labels back: :mod:`store.db.label_reads`.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence

import numpy as np

from store.db.connection import utc_now
from store.db.core import StoreCore, rows_of
from store.db.errors import LabelError, NotFoundError
from store.db.records import LABELS, SOURCES, UNDO, LabelEvent
from store.operators import operator_problem


def check_label_fields(label: str, operator: str, source: str) -> str:
    """Validate a label event's label, operator and source; returns the stripped operator."""
    if label not in LABELS:
        raise LabelError(f"label: expected one of {', '.join(LABELS)}, got {label!r}")
    if source not in SOURCES:
        raise LabelError(f"source: expected one of {', '.join(SOURCES)}, got {source!r}")
    problem = operator_problem(operator, source)
    if problem:
        raise LabelError(f"operator {problem}")
    return operator.strip()


class LabelMixin(StoreCore):
    """:class:`store.db.LabelStore`'s label writes: one event, many events, undo."""

    def append_label(
        self,
        candidate_id: int,
        label: str,
        operator: str,
        source: str = "human",
        model_version: str | None = None,
        note: str | None = None,
        failure_cause: str | None = None,
    ) -> LabelEvent:
        """Append one label event and return it once it is committed durably.

        label: ``feasible`` / ``infeasible`` / ``skip``; operator: who (non-empty); source:
        ``human`` / ``robot`` / ``import`` / ``synthetic``; model_version: the model whose score was
        shown, if any. Raises :class:`LabelError` for a bad value, :class:`NotFoundError` for an
        unknown candidate.
        """
        operator = check_label_fields(label, operator, source)
        candidate_id = int(candidate_id)
        created_at = utc_now()
        values = (candidate_id, label, operator, created_at, source, model_version, note, failure_cause)

        def insert(conn: sqlite3.Connection) -> int:
            self._require_candidate(conn, candidate_id)
            cursor = conn.execute(
                "INSERT INTO label_events (candidate_id, label, operator, created_at, source, model_version, note,"
                " failure_cause) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                values,
            )
            return int(cursor.lastrowid or 0)

        event_id = self._write(insert)
        return LabelEvent(event_id, *values)

    def append_labels(
        self,
        candidate_ids: np.ndarray,
        labels: Sequence[str] | np.ndarray,
        operator: str,
        source: str = "synthetic",
        model_version: str | None = None,
    ) -> int:
        """Append many label events in one transaction (synthetic ground truth, robot batches).

        candidate_ids: (N,) int64; labels: (N,) of ``feasible`` / ``infeasible`` / ``skip``.
        All or nothing; returns N.
        """
        ids = np.asarray(candidate_ids, dtype=np.int64).reshape(-1)
        labels = np.asarray(labels, dtype=str).reshape(-1)
        if len(labels) != len(ids):
            raise LabelError(f"labels: expected {len(ids)} labels for {len(ids)} candidates, got {len(labels)}")
        bad = ~np.isin(labels, LABELS)
        if bad.any():
            raise LabelError(f"labels: expected one of {', '.join(LABELS)}, got {labels[bad][0]!r}")
        operator = check_label_fields(LABELS[0], operator, source)
        created_at = utc_now()
        rows = list(rows_of(ids.tolist(), labels.tolist(), operator, created_at, source, model_version))

        def insert(conn: sqlite3.Connection) -> int:
            known = conn.execute(
                "SELECT count(*) FROM candidates WHERE id IN (SELECT value FROM json_each(?))",
                (json.dumps(ids.tolist()),),
            ).fetchone()[0]
            if known != len(np.unique(ids)):
                raise NotFoundError(f"append_labels: {len(np.unique(ids)) - known} candidate(s) are not in {self.path}")
            conn.executemany(
                "INSERT INTO label_events (candidate_id, label, operator, created_at, source, model_version)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                rows,
            )
            return len(rows)

        return self._write(insert)

    def undo_last(self, operator: str, candidate_id: int | None = None, source: str = "human") -> LabelEvent | None:
        """Cancel ``operator``'s latest effective label by appending an undo event.

        With ``candidate_id``, the operator's current label on that candidate is cancelled (their
        previous label there, if any, becomes current again); without, the operator's most
        recently appended effective label on any candidate. Returns the undo event (its
        ``undoes_event_id`` is the cancelled event, its ``candidate_id`` the candidate to show
        again), or None when there is nothing to undo.
        """
        operator = check_label_fields(LABELS[0], operator, source)

        def undo(conn: sqlite3.Connection) -> LabelEvent | None:
            if candidate_id is None:
                row = conn.execute(
                    "SELECT id, candidate_id FROM effective_label_events WHERE operator = ? ORDER BY id DESC LIMIT 1",
                    (operator,),
                ).fetchone()
            else:
                row = conn.execute(
                    "SELECT id, candidate_id FROM effective_label_events WHERE operator = ? AND candidate_id = ?"
                    " ORDER BY created_at DESC, id DESC LIMIT 1",
                    (operator, int(candidate_id)),
                ).fetchone()
            if row is None:
                return None
            return append_undo(conn, int(row[1]), operator, source, int(row[0]))

        return self._write(undo)

    def undo_event(self, event_id: int, source: str = "human") -> LabelEvent | None:
        """Cancel one label event (an undo event under the same operator is appended).

        For undo per browser tab: only the event given is cancelled, never another one of the same
        operator. Returns the undo event, or None when ``event_id`` is already undone, is itself
        an undo event, or does not exist.
        """
        if source not in SOURCES:
            raise LabelError(f"source: expected one of {', '.join(SOURCES)}, got {source!r}")

        def undo(conn: sqlite3.Connection) -> LabelEvent | None:
            row = conn.execute(
                "SELECT candidate_id, operator FROM effective_label_events WHERE id = ?", (int(event_id),)
            ).fetchone()
            if row is None:
                return None
            return append_undo(conn, int(row[0]), str(row[1]), source, int(event_id))

        return self._write(undo)


def append_undo(conn: sqlite3.Connection, candidate_id: int, operator: str, source: str, event_id: int) -> LabelEvent:
    """Append (inside the caller's write) the undo event that cancels event ``event_id``."""
    values = (candidate_id, UNDO, operator, utc_now(), source, None, None, None, event_id)
    cursor = conn.execute(
        "INSERT INTO label_events (candidate_id, label, operator, created_at, source, model_version, note,"
        " failure_cause, undoes_event_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        values,
    )
    return LabelEvent(int(cursor.lastrowid or 0), *values)
