"""Label events as JSON Lines: one JSON object per line (``binpick db import-labels / export-labels``).

Fields of a line (``export-labels`` writes every field; ``import-labels`` needs the first three):

- ``candidate`` (required): the candidate id as 16 hex digits (:func:`store.candidates.id_to_hex`).
- ``label`` (required): ``feasible``, ``infeasible`` or ``skip``.
- ``operator`` (required): who gave the label (:mod:`store.operators`' rule: 1-64 letters,
  digits, spaces or - _ . @; ``robot`` / ``ground-truth`` only for robot / synthetic events).
- ``scene_id``: the candidate's ``Scene.scene_id``; when given it must match the database.
- ``time``: when the label was given, ISO-8601 with a timezone (``2026-12-14T01:17:11.123Z``),
  between 1970 and 2200; stored as UTC with milliseconds. Default: the time of the import.
- ``source``: ``human``, ``robot``, ``import`` or ``synthetic``. Default (absent or null): ``import``.
- ``model_version``: the model whose score was shown when labelling, or null.
- ``note``, ``failure_cause``: free text or null.

Unknown fields are an error (a misspelt field would otherwise be lost silently). Blank lines
are ignored. A line is a duplicate, and adds nothing, when the same event is already stored:
with ``time``, an event of the same candidate, operator, time, label and source; without it
(its time would be the import's), when the operator's current label of that candidate already
has that label, source and model version. So importing a file a second time adds nothing. Undo events are not exported: an export holds the effective labels (those not
undone), so importing it reproduces every operator's current labels.
"""

from __future__ import annotations

import contextlib
import json
import re
import sqlite3
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from store.candidates import hex_to_id, id_to_hex
from store.db.connection import parse_time, utc_now
from store.db.errors import ImportFormatError, StoreError
from store.db.records import LABELS, SOURCES
from store.operators import operator_problem
from store.write import atomic_file

REQUIRED = ("candidate", "label", "operator")
OPTIONAL = ("scene_id", "time", "source", "model_version", "note", "failure_cause")
_HEX16 = re.compile(r"[0-9a-fA-F]{16}")

#: one parsed line: (line number, candidate id, scene_id, label, operator, time, source,
#: model_version, note, failure_cause, timed: whether the line gave its time).
Row = tuple[int, int, str | None, str, str, str, str, str | None, str | None, str | None, bool]
#: the years a label's ``time`` may fall in (anything else is a typo or a broken clock).
YEARS = (1970, 2200)


def _optional_text(record: dict[str, Any], key: str) -> str | None:
    value = record.get(key)
    if value is not None and not isinstance(value, str):
        raise ValueError(f"{key} must be a string or null, got {value!r}")
    return value


def parse_record(record: Any, now: str) -> tuple:
    """Check one decoded line; returns the row values after the line number. ``ValueError`` says why."""
    if not isinstance(record, dict):
        raise ValueError(f"expected a JSON object, got {type(record).__name__}")
    missing = [k for k in REQUIRED if k not in record]
    if missing:
        raise ValueError(f"missing field(s) {', '.join(missing)}")
    unknown = sorted(set(record) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise ValueError(f"unknown field(s) {', '.join(unknown)} (known: {', '.join(REQUIRED + OPTIONAL)})")
    candidate = record["candidate"]
    if not isinstance(candidate, str) or not _HEX16.fullmatch(candidate):
        raise ValueError(f"candidate must be 16 hex digits, got {candidate!r}")
    label = record["label"]
    if label not in LABELS:
        raise ValueError(f"label must be one of {', '.join(LABELS)}, got {label!r}")
    source = record.get("source")
    source = "import" if source is None else source
    if not isinstance(source, str) or source not in SOURCES:
        raise ValueError(f"source must be one of {', '.join(SOURCES)}, got {source!r}")
    operator = record["operator"]
    if problem := operator_problem(operator, source):
        raise ValueError(f"operator {problem}")
    time = record.get("time")
    if time is None:
        created_at = now
    elif not isinstance(time, str):
        raise ValueError(f"time must be an ISO-8601 string, got {time!r}")
    else:
        try:
            created_at = parse_time(time)
        except (ValueError, OverflowError) as error:
            raise ValueError(f"time: {error}") from None
        if not YEARS[0] <= int(created_at[:4]) < YEARS[1]:
            raise ValueError(f"time {time!r} is outside the years {YEARS[0]}-{YEARS[1] - 1}")
    return (
        hex_to_id(candidate),
        _optional_text(record, "scene_id"),
        label,
        operator.strip(),
        created_at,
        source,
        _optional_text(record, "model_version"),
        _optional_text(record, "note"),
        _optional_text(record, "failure_cause"),
        time is not None,
    )


def parse_lines(lines: Iterable[str] | Iterable[bytes], name: str) -> list[Row]:
    """Parse and check every line; the first bad one raises :class:`ImportFormatError` naming ``name:line``.

    Lines may be ``bytes`` (a file opened in binary): each is decoded as UTF-8 (a BOM on the first is allowed).
    """
    now = utc_now()
    rows: list[Row] = []
    for number, line in enumerate(lines, start=1):
        if isinstance(line, bytes):
            try:
                line = line.decode("utf-8-sig" if number == 1 else "utf-8")
            except UnicodeDecodeError as error:
                raise ImportFormatError(f"{name}:{number}: not UTF-8 text (byte {error.start + 1})") from None
        if not line.strip():
            continue
        try:
            rows.append((number, *parse_record(json.loads(line), now)))
        except json.JSONDecodeError as error:
            raise ImportFormatError(f"{name}:{number}: not valid JSON ({error.msg} at column {error.colno})") from None
        except RecursionError:
            raise ImportFormatError(f"{name}:{number}: JSON nested too deeply") from None
        except ValueError as error:
            raise ImportFormatError(f"{name}:{number}: {error}") from None
    return rows


def insert_rows(conn: sqlite3.Connection, rows: list[Row], name: str) -> tuple[int, int]:
    """Insert parsed rows inside the caller's transaction; returns (imported, duplicates).

    Raises :class:`ImportFormatError` (the caller rolls back) for the first line whose candidate
    is unknown or belongs to another scene than its ``scene_id`` says.
    """
    conn.execute(
        "CREATE TEMP TABLE IF NOT EXISTS import_rows (line INTEGER PRIMARY KEY, candidate_id INTEGER, scene_id TEXT,"
        " label TEXT, operator TEXT, created_at TEXT, source TEXT, model_version TEXT, note TEXT, failure_cause TEXT,"
        " timed INTEGER NOT NULL, present INTEGER NOT NULL DEFAULT 0)"
    )
    try:
        conn.execute("DELETE FROM import_rows")
        conn.executemany("INSERT INTO import_rows VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 0)", rows)
        bad = conn.execute(
            "SELECT r.line, r.candidate_id, r.scene_id, c.scene_id FROM import_rows r"
            " LEFT JOIN candidates c ON c.id = r.candidate_id"
            " WHERE c.id IS NULL OR (r.scene_id IS NOT NULL AND r.scene_id != c.scene_id) ORDER BY r.line LIMIT 1"
        ).fetchone()
        if bad is not None:
            line, candidate_id, claimed, actual = bad
            if actual is None:
                problem = (
                    f"candidate {id_to_hex(candidate_id)} is not in the database (add its scene's candidates first)"
                )
            else:
                problem = f"candidate {id_to_hex(candidate_id)} belongs to scene {actual!r}, not {claimed!r}"
            raise ImportFormatError(f"{name}:{line}: {problem}")
        # duplicates are judged against the events stored before this import, not within the file
        conn.execute(
            "UPDATE import_rows SET present = CASE WHEN timed THEN EXISTS (SELECT 1 FROM label_events e"
            " WHERE e.candidate_id = import_rows.candidate_id AND e.operator = import_rows.operator"
            " AND e.created_at = import_rows.created_at AND e.label = import_rows.label"
            " AND e.source = import_rows.source)"
            " ELSE EXISTS (SELECT 1 FROM operator_labels o WHERE o.candidate_id = import_rows.candidate_id"
            " AND o.operator = import_rows.operator AND o.label = import_rows.label"
            " AND o.source = import_rows.source AND o.model_version IS import_rows.model_version) END"
        )
        cursor = conn.execute(
            "INSERT INTO label_events (candidate_id, label, operator, created_at, source, model_version, note,"
            " failure_cause) SELECT r.candidate_id, r.label, r.operator, r.created_at, r.source, r.model_version,"
            " r.note, r.failure_cause FROM import_rows r WHERE r.present = 0 ORDER BY r.line"
        )
        imported = cursor.rowcount
    finally:
        with contextlib.suppress(sqlite3.Error):  # never mask the error that got us here (e.g. a full disk)
            conn.execute("DELETE FROM import_rows")
    return imported, len(rows) - imported


def export_records(
    conn: sqlite3.Connection, operator: str | None = None, scene_id: str | None = None
) -> Iterable[dict[str, Any]]:
    """The effective label events as line objects, oldest first (by time, then append order)."""
    where = []
    params: list[Any] = []
    if operator is not None:
        where.append("e.operator = ?")
        params.append(operator)
    if scene_id is not None:
        where.append("c.scene_id = ?")
        params.append(scene_id)
    sql = (
        "SELECT e.candidate_id, c.scene_id, e.label, e.operator, e.created_at, e.source, e.model_version, e.note,"
        " e.failure_cause FROM effective_label_events e JOIN candidates c ON c.id = e.candidate_id"
        f" {'WHERE ' + ' AND '.join(where) if where else ''} ORDER BY e.created_at, e.id"
    )
    keys = ("scene_id", "label", "operator", "time", "source", "model_version", "note", "failure_cause")
    for row in conn.execute(sql, params):
        yield {"candidate": id_to_hex(row[0]), **dict(zip(keys, row[1:], strict=True))}


def write_file(conn: sqlite3.Connection, path: Path, operator: str | None, scene_id: str | None) -> int:
    """Write the export to ``path`` atomically (temporary file, fsync, rename); returns the line count."""
    if path.is_dir():
        raise StoreError(f"{path}: is a folder; give the label file to write")
    count = 0
    try:
        with atomic_file(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
            for record in export_records(conn, operator, scene_id):
                fh.write(json.dumps(record, ensure_ascii=False) + "\n")
                count += 1
    except OSError as error:
        raise StoreError(f"{path}: cannot write the label file ({error.strerror or error})") from None
    return count
