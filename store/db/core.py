"""The connection, lock and lifecycle every part of :class:`store.db.LabelStore` shares.

:class:`StoreCore` holds one connection guarded by a re-entrant lock (so the app may call the
store from any thread), opens and migrates the file, and gives the per-concern parts (the mixins
of :mod:`store.db.store`) their two ways in: :meth:`StoreCore._read` (under the lock) and
:meth:`StoreCore._write` (one ``BEGIN IMMEDIATE`` transaction, committed durably on return; see
:mod:`store.db.connection`). The small helpers below are shared by those parts.
"""

from __future__ import annotations

import itertools
import json
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Self, TypeVar

from sqlite_utils import Database

from store.candidates import id_to_hex
from store.db.connection import BATCH_PATIENCE, WritePatience, connect, is_full, write
from store.db.errors import NotFoundError, StoreError, StoreFullError
from store.db.schema import check_not_newer, known_migrations, migrate
from store.errors import ConfigError
from store.jsonio import json_safe

T = TypeVar("T")


class StoreCore:
    """One database connection, its lock, its write patience, and opening and closing the file."""

    def __init__(self, conn: sqlite3.Connection, path: Path | str, patience: WritePatience = BATCH_PATIENCE) -> None:
        """Use :meth:`open`; this wraps an already configured connection."""
        self._conn = conn
        self.path = path
        self.patience = patience
        #: the sqlite-utils view of the connection, for ad-hoc reads; write through the methods.
        self.db = Database(conn)
        self._lock = Guard(path)
        #: queue query -> (epoch marks, resume key) of its labelled prefix; see ``QueueMixin._prefix_queue``.
        self._queue_starts: dict[tuple, tuple[tuple, tuple[float, int]]] = {}

    # ----------------------------------------------------------------------------- lifecycle

    @classmethod
    def open(
        cls,
        path: Path | str,
        *,
        create: bool = True,
        synchronous: str = "FULL",
        init_empty: bool = False,
        patience: WritePatience = BATCH_PATIENCE,
    ) -> Self:
        """Open (and with ``create`` make) the database at ``path`` and apply pending migrations.

        ``":memory:"`` gives a private in-memory database (tests). Raises
        :class:`SchemaVersionError` for a database written by a newer binpick, :class:`StoreError`
        for a missing file when ``create`` is False, a file that is not a database, or an empty
        (zero-byte) file unless ``init_empty`` (``binpick db init``): an empty file where a
        database should be is a lost or truncated database, never silently a new one.
        ``synchronous``: ``"FULL"`` (default; every acknowledged label survives a power cut) or
        ``"NORMAL"`` (survives a killed process; see :func:`store.db.connection.connect`).
        ``patience``: how long each write waits for another process's write lock before
        :class:`StoreBusyError` (default :data:`~store.db.connection.BATCH_PATIENCE`; settable
        later through :attr:`patience`).
        """
        if str(path) != ":memory:":
            path = Path(path)
            if not create and not path.exists():
                raise StoreError(f"{path}: no database here (create one with 'binpick db init --db {path}')")
            if path.is_dir():
                raise StoreError(f"{path}: is a folder, expected a database file")
            if not init_empty and _stays_empty(path):
                raise StoreError(
                    f"{path}: is an empty file, not a database (truncated?); restore a backup, or make it a new"
                    f" database with 'binpick db init --db {path}'"
                )
        conn = connect(path, synchronous=synchronous)
        store = cls(conn, path, patience)
        try:
            store._migrate()
        except BaseException:
            conn.close()
            raise
        return store

    def _migrate(self) -> None:
        def apply(conn: sqlite3.Connection) -> list[str]:
            return migrate(self.db, self.path)

        try:
            check_not_newer(self.db, self.path)  # before taking the write lock: refuse early
            write(self._conn, apply, self.path)
        except sqlite3.DatabaseError as error:
            raise StoreError(f"{self.path}: not a usable binpick database ({error})") from None

    def close(self) -> None:
        """Close the connection; the store cannot be used afterwards.

        No ``ANALYZE`` / ``PRAGMA optimize`` is ever run: the queue's queries are written for
        the plans SQLite picks without statistics, and a test pins those plans.
        """
        with self._lock:
            self._conn.close()
            self.closed = True

    #: True once :meth:`close` ran (background threads watching the store stop then)
    closed = False

    @property
    def patience(self) -> WritePatience:
        """How long each write of this store waits for another process's write lock."""
        return self._patience

    @patience.setter
    def patience(self, patience: WritePatience) -> None:
        if not isinstance(patience, WritePatience):
            raise ConfigError(f"patience: expected a WritePatience, got {patience!r}")
        self._patience = patience

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        """Number of schema migrations applied (== ``PRAGMA user_version``)."""
        return int(self._read("PRAGMA user_version")[0][0])

    @staticmethod
    def latest_schema_version() -> int:
        """Number of schema migrations this binpick knows."""
        return len(known_migrations())

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check``: ``"ok"`` for a sound file, else SQLite's first complaint."""
        return str(self._read("PRAGMA integrity_check")[0][0])

    def durability(self) -> dict[str, str]:
        """The connection's durability settings: ``journal_mode`` (``wal``; ``memory`` for
        ``":memory:"``) and ``synchronous`` (``FULL`` or ``NORMAL``, see :meth:`open`)."""
        journal = str(self._read("PRAGMA journal_mode")[0][0])
        level = int(self._read("PRAGMA synchronous")[0][0])
        return {"journal_mode": journal, "synchronous": {0: "OFF", 1: "NORMAL", 2: "FULL", 3: "EXTRA"}[level]}

    # ----------------------------------------------------------------------------- reads and writes

    def _read(self, sql: str, params: Sequence[Any] | dict[str, Any] = ()) -> list[tuple]:
        with self._lock:
            return self._conn.execute(sql, params).fetchall()

    def _read_one(self, sql: str, params: Sequence[Any], what: str) -> tuple:
        """The first row of ``sql``; :class:`NotFoundError` "``what`` is not in PATH" when there is none."""
        rows = self._read(sql, params)
        if not rows:
            raise NotFoundError(f"{what} is not in {self.path}")
        return rows[0]

    def _require_candidate(self, conn: sqlite3.Connection, candidate_id: int) -> None:
        """:class:`NotFoundError` unless candidate ``candidate_id`` is stored (inside a write)."""
        if conn.execute("SELECT 1 FROM candidates WHERE id = ?", (candidate_id,)).fetchone() is None:
            raise NotFoundError(f"candidate {hex_id(candidate_id)} is not in {self.path}")

    def _write(self, fn: Callable[[sqlite3.Connection], T]) -> T:
        with self._lock:
            try:
                return write(self._conn, fn, self.path, self._patience)
            except sqlite3.IntegrityError as error:
                raise StoreError(f"{self.path}: write refused by the database ({error})") from None


class Guard:
    """The store's re-entrant lock; a SQLite failure inside it (a corrupt page, an I/O error) leaves as
    one :class:`StoreError` naming the file instead of a bare ``sqlite3.DatabaseError``."""

    def __init__(self, path: Path | str) -> None:
        self._lock = threading.RLock()
        self._path = path

    def __enter__(self) -> None:
        self._lock.acquire()

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, _tb: object) -> None:
        self._lock.release()
        if isinstance(error, sqlite3.DatabaseError) and is_full(error):
            raise StoreFullError(
                f"{self._path}: the disk is full (or the database reached its page limit); nothing of this"
                " write was stored: free space and retry"
            ) from None
        if isinstance(error, sqlite3.DatabaseError) and not isinstance(error, sqlite3.IntegrityError):
            raise StoreError(
                f"{self._path}: database error ({error}); check it with PRAGMA integrity_check or restore a backup"
            ) from None


def _stays_empty(path: Path, patience_s: float = 1.0) -> bool:
    """True when ``path`` is a zero-byte file that stays empty for ``patience_s``.

    Another process creating the database right now has an empty file for the few milliseconds
    between SQLite creating it and writing the WAL header; a lost or truncated database stays empty.
    """
    deadline = time.monotonic() + patience_s
    while path.is_file() and path.stat().st_size == 0:
        if time.monotonic() > deadline:
            return True
        time.sleep(0.02)
    return False


# --- helpers of the store's parts --------------------------------------------------------------


def dumps(value: Any) -> str:
    """``value`` as canonical JSON text (sorted keys; NaN / inf become null)."""
    return json.dumps(json_safe(value, finite=False), sort_keys=True, allow_nan=False)


def hex_id(candidate_id: int) -> str:
    """A candidate id as its 16 hex digits (for messages)."""
    return str(id_to_hex(int(candidate_id)))


def where_equal(*terms: tuple[str, Any]) -> tuple[str, tuple[Any, ...]]:
    """A ``WHERE column = ? AND ...`` clause of the ``(column, value)`` terms whose value is not None, and its parameters."""
    used = [(column, value) for column, value in terms if value is not None]
    if not used:
        return "", ()
    return "WHERE " + " AND ".join(f"{column} = ?" for column, _ in used), tuple(v for _, v in used)


def rows_of(*columns: Any) -> Iterable[tuple]:
    """Row tuples for ``executemany`` from columns: lists (one value per row) or scalars (repeated).

    The rows are zipped in C; no Python loop runs per candidate.
    """
    lengths = {len(c) for c in columns if isinstance(c, list)}
    assert len(lengths) == 1, f"expected list columns of one length, got lengths {lengths}"
    # strict=False: the repeated scalars are endless; the list columns have one length (above)
    return zip(*(c if isinstance(c, list) else itertools.repeat(c) for c in columns), strict=False)


def bump_epoch(conn: sqlite3.Connection, name: str) -> None:
    """Count one change of ``name`` in the ``epochs`` table (inside the caller's write): the queue's
    remembered starts of every process are dropped when a change may have moved them."""
    conn.execute(
        "INSERT INTO epochs (name, value) VALUES (?, 1) ON CONFLICT (name) DO UPDATE SET value = value + 1", (name,)
    )
