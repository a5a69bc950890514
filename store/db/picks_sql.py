"""SQL of robot pick attempts (the ``picks`` table, m004): import, listing, edits, statistics.

Functions take a connection inside the caller's transaction (writes) or lock (reads); the
public surface is :class:`store.db.LabelStore`'s ``import_picks``, ``pick_attempts``,
``set_pick_cause``, ``set_pick_note``, ``pick_stats`` and ``robot_agreement``
(:class:`store.db.picks.PickMixin`). Every attempt
that gives a label (:func:`store.picklog.robot_label`) appends one label event of source
``robot``, operator ``robot``, with the attempt's approach mode; a 4-DoF one is kept out of the
current-label views (m004).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from typing import Any

import numpy as np

from store.db.records import NewPick, PickAttempt

ROBOT = "robot"

ATTEMPT_COLUMNS = (
    "id, candidate_id, scene_id, success, failure_cause, created_at, model_version, approach, T_camera_gripper,"
    " width_m, width_at_close_m, attempt, cycle, matched, record, log_path, log_line, label_event_id, notes,"
    " cause_set_by"
)

_INSERT = (
    "INSERT OR IGNORE INTO picks (import_key, scene_id, candidate_id, success, failure_cause, created_at,"
    " model_version, approach, T_camera_gripper, width_m, width_at_close_m, attempt, cycle, matched, record,"
    " log_path, log_line) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)
_LABEL = (
    "INSERT INTO label_events (candidate_id, label, operator, created_at, source, model_version, failure_cause,"
    " approach) VALUES (?, ?, ?, ?, ?, ?, ?, ?)"
)


def insert_picks(conn: sqlite3.Connection, picks: Sequence[NewPick]) -> tuple[int, int, int]:
    """Insert ``picks`` and their robot label events; returns (inserted, duplicates, inserted ones
    whose grasp was a stored candidate: ``matched``).

    A pick whose import key is stored already (an earlier import, or the same line twice) is a
    duplicate and adds nothing, not even a label event."""
    inserted = matched = 0
    for p in picks:  # one row each (and its label): SQLite's own speed, no geometry here
        pose = None if p.T_camera_gripper is None else json.dumps(p.T_camera_gripper)
        cursor = conn.execute(
            _INSERT,
            (
                p.key, p.scene_id, p.candidate_id, int(p.success), p.failure_cause, p.created_at, p.model_version,
                p.approach, pose, p.width_m, p.width_at_close_m, p.attempt, p.cycle, int(p.matched), p.record,
                p.log_path, p.log_line,
            ),
        )  # fmt: skip
        if cursor.rowcount != 1:
            continue
        inserted += 1
        matched += int(p.matched)
        if p.robot_label is not None:
            event = conn.execute(
                _LABEL,
                (
                    p.candidate_id,
                    p.robot_label,
                    ROBOT,
                    p.created_at,
                    ROBOT,
                    p.model_version,
                    p.failure_cause,
                    p.approach,
                ),
            ).lastrowid
            conn.execute("UPDATE picks SET label_event_id = ? WHERE id = ?", (event, cursor.lastrowid))
    return inserted, len(picks) - inserted, matched


def attempt_from_row(row: Sequence[Any]) -> PickAttempt:
    values = list(row)
    values[3] = bool(values[3])
    if values[8] is not None:
        values[8] = np.array(json.loads(values[8]), dtype=np.float64).reshape(4, 4)
    values[13] = None if values[13] is None else bool(values[13])
    values[14] = json.loads(values[14]) if values[14] else {}
    return PickAttempt(*values)


def select_attempts(
    conn: sqlite3.Connection,
    *,
    outcome: str | None = None,
    cause: str | None = None,
    model_version: str | None = None,
    scene_id: str | None = None,
    pick_id: int | None = None,
) -> list[PickAttempt]:
    """Attempts, oldest first, filtered: ``outcome`` ``success`` / ``failure``; ``cause`` a failure
    cause (``"none"``: failures without one); ``model_version``, ``scene_id``, ``pick_id`` exact."""
    terms, params = [], []
    if outcome is not None:
        terms.append("success = ?")
        params.append(int(outcome == "success"))
    if cause == "none":
        terms.append("success = 0 AND failure_cause IS NULL")
    elif cause is not None:
        terms.append("failure_cause = ?")
        params.append(cause)
    for column, value in (("model_version", model_version), ("scene_id", scene_id), ("id", pick_id)):
        if value is not None:
            terms.append(f"{column} = ?")
            params.append(value)
    where = f" WHERE {' AND '.join(terms)}" if terms else ""
    rows = conn.execute(f"SELECT {ATTEMPT_COLUMNS} FROM picks{where} ORDER BY id", params).fetchall()
    return [attempt_from_row(r) for r in rows]


def set_cause(conn: sqlite3.Connection, pick_id: int, cause: str | None, operator: str, now: str) -> PickAttempt:
    """Set (or correct) a failed attempt's cause; the robot's label of it follows the new cause:
    its label event is undone and a new one appended when the label changes."""
    from store.picklog import robot_label  # store.picklog imports store.db

    (attempt,) = select_attempts(conn, pick_id=pick_id)
    old = robot_label(attempt.success, attempt.failure_cause)
    new = robot_label(attempt.success, cause)
    event_id = attempt.label_event_id
    if old != new:
        live = (
            event_id is not None
            and not conn.execute("SELECT 1 FROM label_events WHERE undoes_event_id = ?", (event_id,)).fetchone()
        )
        if live:
            conn.execute(
                "INSERT INTO label_events (candidate_id, label, operator, created_at, source, undoes_event_id,"
                " approach) VALUES (?, 'undo', ?, ?, ?, ?, ?)",
                (attempt.candidate_id, ROBOT, now, ROBOT, event_id, attempt.approach),
            )
        event_id = None
        if new is not None:
            event_id = conn.execute(
                _LABEL,
                (attempt.candidate_id, new, ROBOT, now, ROBOT, attempt.model_version, cause, attempt.approach),
            ).lastrowid
    conn.execute(
        "UPDATE picks SET failure_cause = ?, cause_set_by = ?, label_event_id = ? WHERE id = ?",
        (cause, operator, event_id, pick_id),
    )
    return select_attempts(conn, pick_id=pick_id)[0]


def _rates(rows: Sequence[Sequence[Any]]) -> dict[str, dict[str, Any]]:
    """{key: {attempts, successes, rate}} from (key, attempts, successes) rows."""
    return {
        str(key): {"attempts": int(n), "successes": int(ok), "rate": round(ok / n, 4) if n else None}
        for key, n, ok in rows
    }


def stats(conn: sqlite3.Connection) -> dict[str, Any]:
    """Success rate overall and by failure cause, scene (its file, and capture), part (the log's
    ``part`` key, when given), model version and approach mode. ``by_cause``: the failures per cause (``none``:
    without one), with their share of all attempts."""
    n, ok = conn.execute("SELECT count(*), coalesce(sum(success), 0) FROM picks").fetchone()

    def by(expr: str) -> dict[str, dict[str, Any]]:
        rows = conn.execute(
            f"SELECT {expr} AS k, count(*), sum(success) FROM picks WHERE {expr} IS NOT NULL GROUP BY k ORDER BY k"
        ).fetchall()
        return _rates(rows)

    causes = conn.execute(
        "SELECT coalesce(failure_cause, 'none'), count(*) FROM picks WHERE success = 0 GROUP BY 1 ORDER BY 2 DESC, 1"
    ).fetchall()
    return {
        "attempts": int(n),
        "successes": int(ok),
        "rate": round(ok / n, 4) if n else None,
        "by_cause": {c: {"failures": int(k), "share": round(k / n, 4)} for c, k in causes},
        "by_scene": by(
            "(SELECT s.path || coalesce(' [' || s.capture || ']', '') FROM scenes s WHERE s.scene_id = picks.scene_id)"
        ),
        "by_part": by("json_extract(record, '$.part')"),
        "by_model_version": by("coalesce(model_version, 'none')"),
        "by_approach": by("approach"),
    }


def robot_agreement(conn: sqlite3.Connection) -> dict[str, Any]:
    """Agreement between operators (sources ``human`` and ``import``) and the robot on the same
    candidates: current feasible / infeasible labels only (skips and 4-DoF outcomes left out).

    ``candidates``: candidates labelled by the robot and by at least one operator; ``agreeing``:
    those where every operator's label equals the robot's; ``fraction``; ``by_operator``: per
    operator, the candidates both labelled and how many agree."""
    pairs = (
        "FROM operator_labels r JOIN operator_labels o ON o.candidate_id = r.candidate_id AND o.operator != r.operator"
        " WHERE r.operator = :robot AND r.source = :robot AND r.label != 'skip' AND o.label != 'skip'"
        " AND o.source IN ('human', 'import')"
    )
    n, agreeing = conn.execute(
        "SELECT count(*), coalesce(sum(all_agree), 0) FROM"
        f" (SELECT min(o.label = r.label) AS all_agree {pairs} GROUP BY o.candidate_id)",
        {"robot": ROBOT},
    ).fetchone()
    by_operator = conn.execute(
        f"SELECT o.operator, count(*), sum(o.label = r.label) {pairs} GROUP BY o.operator ORDER BY o.operator",
        {"robot": ROBOT},
    ).fetchall()
    return {
        "candidates": int(n),
        "agreeing": int(agreeing),
        "fraction": round(agreeing / n, 4) if n else None,
        "by_operator": {op: {"candidates": int(c), "agreeing": int(a)} for op, c, a in by_operator},
    }
