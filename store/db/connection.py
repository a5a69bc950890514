"""Opening a database file with the settings that make every acknowledged write durable.

- ``journal_mode=WAL``: readers never block the writer and the writer never blocks readers.
- ``synchronous=FULL``: in WAL mode the WAL is fsynced at every commit, so a committed label
  survives a power cut as well as a killed process (``NORMAL`` would survive only the latter).
- ``BEGIN IMMEDIATE`` for every write: a writer takes the write lock at the start of its
  transaction, waiting (polling, up to its :class:`WritePatience`) instead of failing half-way,
  then :class:`StoreBusyError`; a transaction that still meets a busy database is retried
  ``WRITE_ATTEMPTS`` times. Batch writers (the command line) wait :data:`BATCH_PATIENCE`; the
  app, where a person waits on a key press, :data:`OPERATOR_PATIENCE`. Reads wait through
  SQLite's ``busy_timeout``.
- ``foreign_keys=ON``: a label cannot name a candidate that does not exist.

The connection runs with ``isolation_level=None`` (no implicit transactions): a transaction is
open only inside :func:`write`, so nothing is ever left uncommitted by accident.
"""

from __future__ import annotations

import math
import random
import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TypeVar

from store.db.errors import StoreBusyError, StoreError
from store.errors import ConfigError

T = TypeVar("T")

#: how long one attempt waits for the write lock (SQLite's busy handler), seconds.
BUSY_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class WritePatience:
    """How long one write waits for the database's write lock before :class:`StoreBusyError`.

    seconds: > 0 and finite. A batch writer (an import, ``label-from-ground-truth``) can wait
    out another process's long transaction; an operator pressing a key should be told soon
    that the label was not saved, and press again.
    """

    seconds: float

    def __post_init__(self) -> None:
        if isinstance(self.seconds, bool) or not isinstance(self.seconds, int | float):
            raise ConfigError(f"WritePatience.seconds: expected a number of seconds, got {self.seconds!r}")
        if not math.isfinite(self.seconds) or self.seconds <= 0:
            raise ConfigError(f"WritePatience.seconds: expected a finite number > 0, got {self.seconds!r}")


#: what batch writers wait for the write lock: command-line imports, exports, retrains
BATCH_PATIENCE = WritePatience(60.0)
#: what the app waits before telling the operator a label was not saved
OPERATOR_PATIENCE = WritePatience(3.0)
#: attempts at a write transaction before giving up with :class:`StoreBusyError`.
WRITE_ATTEMPTS = 4
#: WAL size kept on disk after a checkpoint; reusing the file keeps commits to one fsync.
JOURNAL_SIZE_LIMIT = 64 * 2**20


def utc_now() -> str:
    """The current time as UTC ISO-8601 with milliseconds and ``Z``: ``2026-12-14T01:17:11.123Z``."""
    return format_time(datetime.now(UTC))


def format_time(moment: datetime) -> str:
    """A timezone-aware datetime as UTC ISO-8601 with milliseconds and ``Z``."""
    m = moment.astimezone(UTC)
    return f"{m.year:04d}-{m.month:02d}-{m.day:02d}T{m.hour:02d}:{m.minute:02d}:{m.second:02d}.{m.microsecond // 1000:03d}Z"


def parse_time(text: str) -> str:
    """Normalise an ISO-8601 time with a timezone (``Z`` or ``+hh:mm``) to UTC ms ``...Z``.

    Raises ``ValueError`` with the reason for a malformed or naive (zone-less) time.
    """
    moment = datetime.fromisoformat(text)
    if moment.tzinfo is None:
        raise ValueError(f"time {text!r} has no timezone (write it in UTC with a trailing Z)")
    return format_time(moment)


def is_full(error: sqlite3.Error) -> bool:
    """Whether ``error`` is SQLite's "database or disk is full" (SQLITE_FULL)."""
    return getattr(error, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL or "disk is full" in str(error)


def _is_busy(error: sqlite3.OperationalError) -> bool:
    message = str(error).lower()
    return "locked" in message or "busy" in message


#: accepted values of ``synchronous``: FULL (durable across power loss) or NORMAL (across crashes).
SYNCHRONOUS = ("FULL", "NORMAL")


def connect(path: Path | str, synchronous: str = "FULL") -> sqlite3.Connection:
    """A connection to ``path`` (``":memory:"`` for a private in-memory database), configured as above.

    synchronous: ``"FULL"`` (the default: a returned commit survives a power cut) or ``"NORMAL"``
    (a returned commit survives the process being killed, but the last commits before a power
    cut or kernel crash may be lost; commits then cost no fsync).
    """
    if synchronous not in SYNCHRONOUS:
        raise StoreError(f"synchronous: expected FULL or NORMAL, got {synchronous!r}")
    try:
        conn = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False)
        conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
        if str(path) != ":memory:":
            mode = _retry_busy(lambda: conn.execute("PRAGMA journal_mode = WAL").fetchone()[0], path)
            if str(mode).lower() != "wal":
                raise StoreError(f"{path}: cannot switch the database to WAL mode (got {mode!r})")
        conn.execute(f"PRAGMA synchronous = {synchronous}")
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute(f"PRAGMA journal_size_limit = {JOURNAL_SIZE_LIMIT}")
    except sqlite3.DatabaseError as error:
        raise StoreError(f"{path}: not a usable SQLite database ({error})") from None
    return conn


def _retry_busy(fn: Callable[[], T], path: Path | str) -> T:
    for attempt in range(WRITE_ATTEMPTS):
        try:
            return fn()
        except sqlite3.OperationalError as error:
            if not _is_busy(error) or attempt == WRITE_ATTEMPTS - 1:
                if _is_busy(error):
                    raise StoreBusyError(f"{path}: the database stayed locked by another process") from None
                raise
            time.sleep(0.05 * 2**attempt)
    raise AssertionError("unreachable")


def _begin_immediate(conn: sqlite3.Connection, path: Path | str, patience: WritePatience) -> None:
    """``BEGIN IMMEDIATE``, polling for the write lock with short jittered sleeps for up to
    ``patience``, then :class:`StoreBusyError`.

    SQLite's own busy handler sleeps in steps of up to 100 ms, far longer than a label commit
    holds the lock, so under contention it wastes most of the time; polling every 0.2-5 ms
    keeps several writers' throughput close to one writer's.
    """
    deadline = time.monotonic() + patience.seconds
    conn.execute("PRAGMA busy_timeout = 0")
    try:
        pause = 0.0002
        while True:
            try:
                conn.execute("BEGIN IMMEDIATE")
                return
            except sqlite3.OperationalError as error:
                if not _is_busy(error):
                    raise
                if time.monotonic() > deadline:
                    raise StoreBusyError(
                        f"{path}: another process held the write lock for over {patience.seconds:g} s"
                    ) from None
                time.sleep(random.uniform(pause, 2 * pause))
                pause = min(pause * 1.5, 0.005)
    finally:
        conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")


def write(
    conn: sqlite3.Connection,
    fn: Callable[[sqlite3.Connection], T],
    path: Path | str,
    patience: WritePatience = BATCH_PATIENCE,
) -> T:
    """Run ``fn(conn)`` in one ``BEGIN IMMEDIATE`` transaction and commit; return its result.

    Returns only after ``COMMIT`` has succeeded (and, with ``synchronous=FULL``, the WAL is on
    disk). The write lock is awaited for up to ``patience`` (then :class:`StoreBusyError`); a
    transaction that meets a busy database after that is retried (``WRITE_ATTEMPTS`` times);
    any other error rolls back and propagates.
    """

    def attempt() -> T:
        _begin_immediate(conn, path, patience)
        try:
            result = fn(conn)
            conn.execute("COMMIT")
        except BaseException:
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise
        return result

    return _retry_busy(attempt, path)
