"""Label events in and out as JSON Lines, and the record of every file exported (the ``exports`` table).

The line format and its checks are :mod:`store.db.labels_io`'s; this part runs them inside the
store's lock and transactions.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable
from pathlib import Path

from store.db import labels_io
from store.db.connection import utc_now
from store.db.core import StoreCore
from store.db.errors import NotFoundError, StoreError
from store.db.records import ExportRecord, ImportResult
from store.scene import sha256_file


class ExportMixin(StoreCore):
    """:class:`store.db.LabelStore`'s JSON Lines import and export, and its export records."""

    def record_export(self, what: str, path: Path | str, count: int) -> ExportRecord:
        """Record that ``count`` items of kind ``what`` were written to the file ``path`` (hashed now)."""
        path = Path(path).absolute()
        digest = sha256_file(path)
        created_at = utc_now()

        def insert(conn: sqlite3.Connection) -> int:
            cursor = conn.execute(
                "INSERT INTO exports (what, path, sha256, count, created_at) VALUES (?, ?, ?, ?, ?)",
                (what, str(path), digest, int(count), created_at),
            )
            return int(cursor.lastrowid or 0)

        return ExportRecord(self._write(insert), what, str(path), digest, int(count), created_at)

    def exports(self) -> list[ExportRecord]:
        """Everything exported, oldest first."""
        rows = self._read("SELECT id, what, path, sha256, count, created_at FROM exports ORDER BY id")
        return [ExportRecord(*r) for r in rows]

    def import_labels(
        self, source: Path | str | Iterable[str] | Iterable[bytes], *, name: str | None = None, dry_run: bool = False
    ) -> ImportResult:
        """Append the label events of a JSON Lines file (or an iterable of lines), all or nothing.

        Fields per line: see :mod:`store.db.labels_io`. Every line is checked before anything is
        written; a bad line raises :class:`ImportFormatError` naming the file and line number, and
        nothing is written. Events identical to one already stored (same candidate, operator,
        time, label and source) are skipped, so importing a file twice adds nothing.
        ``dry_run``: check everything and count, then roll back (nothing is written).
        """
        if isinstance(source, str | Path):
            path = Path(source)
            if not path.is_file():
                raise NotFoundError(f"{path}: no such label file")
            try:
                with open(path, "rb") as fh:
                    rows = labels_io.parse_lines(fh, name or str(path))
            except OSError as error:
                raise StoreError(f"{path}: cannot read the label file ({error.strerror or error})") from None
            label = name or str(path)
        else:
            label = name or "<input>"
            rows = labels_io.parse_lines(source, label)

        def insert(conn: sqlite3.Connection) -> ImportResult:
            imported, duplicates = labels_io.insert_rows(conn, rows, label)
            result = ImportResult(label, imported, duplicates)
            if dry_run:
                raise _RolledBack(result)
            return result

        try:
            return self._write(insert)
        except _RolledBack as rolled_back:
            return rolled_back.result

    def export_labels(self, path: Path | str, operator: str | None = None, scene_id: str | None = None) -> ExportRecord:
        """Write every effective label event (not undone; no undo events) as JSON Lines, oldest first.

        The file is written to a temporary name, fsynced and renamed, so it is whole or absent.
        The export is recorded in ``exports`` (what ``"label_events"``, sha256, count); when that
        record cannot be written (a read-only or full database) the file is removed again.
        """
        path = Path(path)
        with self._lock:
            count = labels_io.write_file(self._conn, path, operator, scene_id)
        try:
            return self.record_export("label_events", path, count)
        except BaseException:  # a read-only or full database: the export failed, so it leaves no file
            path.unlink(missing_ok=True)
            raise

    def label_lines(self, operator: str | None = None, scene_id: str | None = None) -> list[str]:
        """The export of :meth:`export_labels` as a list of JSON lines (no trailing newlines)."""
        with self._lock:
            return [json.dumps(r, ensure_ascii=False) for r in labels_io.export_records(self._conn, operator, scene_id)]


class _RolledBack(Exception):
    """Raised inside a write transaction to roll it back on purpose (a dry run)."""

    def __init__(self, result: ImportResult) -> None:
        super().__init__("dry run")
        self.result = result
