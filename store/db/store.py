"""``LabelStore``: the one place through which binpick reads and writes its SQLite database.

One ``LabelStore`` holds one connection, guarded by a lock, so the app may call it from any
thread; several processes may open the same file at once (see :mod:`store.db.connection`).
Every write method returns only after its transaction has been committed durably.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from sqlite_utils import Database

from store.candidates import Candidates, id_to_hex
from store.db import labels_io, queue_sql
from store.db import picks as picks_sql
from store.db.connection import BATCH_PATIENCE, WritePatience, connect, is_full, utc_now, write
from store.db.errors import LabelError, NotFoundError, StoreError, StoreFullError
from store.db.records import (
    DISPUTED,
    LABELS,
    SOURCES,
    UNDO,
    Disagreement,
    ExportRecord,
    ImportResult,
    LabelEvent,
    ModelRecord,
    NewPick,
    PickAttempt,
    PickRecord,
    QueueOrder,
    RelinkResult,
    SceneRecord,
)
from store.db.schema import check_not_newer, known_migrations, migrate
from store.errors import ConfigError
from store.jsonio import json_safe
from store.operators import operator_problem
from store.scene import Scene, sha256_file

T = TypeVar("T")

#: how long a browser tab's lease on the candidate it shows lasts unless renewed, seconds
LEASE_S = 30.0
#: candidates looked at per query when claiming one
CLAIM_CHUNK = 64

#: candidate geometry columns, in the order :func:`_geometry_matrix` fills them.
GEOMETRY_COLUMNS: tuple[str, ...] = (
    "c1_u", "c1_v", "c2_u", "c2_v",
    "c1_x", "c1_y", "c1_z", "c2_x", "c2_y", "c2_z",
    "center_u", "center_v", "center_x", "center_y", "center_z",
    "angle_rad", "width_m", "width_px", "finger_px", "quality",
)  # fmt: skip

_EVENT_COLUMNS = (
    "id, candidate_id, label, operator, created_at, source, model_version, note, failure_cause, undoes_event_id"
)


def _dumps(value: Any) -> str:
    return json.dumps(json_safe(value, finite=False), sort_keys=True, allow_nan=False)


def _geometry_matrix(candidates: Candidates) -> np.ndarray:
    """(N, 20) float64 geometry columns of ``candidates`` in :data:`GEOMETRY_COLUMNS` order."""
    n = len(candidates)
    return np.column_stack(
        [
            candidates.contacts_uv.reshape(n, 4),
            candidates.contacts_m.reshape(n, 6),
            candidates.center_uv,
            candidates.center_m,
            candidates.angle_rad,
            candidates.width_m,
            candidates.width_px,
            candidates.finger_px,
            candidates.quality,
        ]
    ).astype(np.float64)


def _event(row: Sequence[Any]) -> LabelEvent:
    return LabelEvent(*row)


def _latest_in_scene(columns: str, operator: str | None, group_by: str) -> str:
    """SQL selecting ``columns`` (then the ordering key) of the latest effective label event per
    ``group_by`` among the candidates of ``:scene`` (only ``:operator``'s when ``operator`` is given)."""
    return (
        f"SELECT {columns}, max(e.created_at || printf('%020d', e.id))"
        " FROM candidates c CROSS JOIN label_events e ON e.candidate_id = c.id"
        " WHERE c.scene_id = :scene AND +e.undoes_event_id IS NULL AND e.approach IS NOT '4dof'"
        + (" AND e.operator = :operator" if operator is not None else "")
        + " AND NOT EXISTS (SELECT 1 FROM label_events u WHERE u.undoes_event_id = e.id)"
        f" GROUP BY {group_by}"
    )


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


class LabelStore:
    """The binpick database: scenes, candidates, label events, predictions, models, picks, exports.

    Open with :meth:`open` (creates and migrates the file) and close with :meth:`close` or a
    ``with`` block. Candidate ids are the int64 :attr:`Candidates.ids`; scene ids are
    :attr:`Scene.scene_id`.
    """

    def __init__(self, conn: sqlite3.Connection, path: Path | str, patience: WritePatience = BATCH_PATIENCE) -> None:
        """Use :meth:`open`; this wraps an already configured connection."""
        self._conn = conn
        self.path = path
        self.patience = patience
        #: the sqlite-utils view of the connection, for ad-hoc reads; write through the methods.
        self.db = Database(conn)
        self._lock = _Guard(path)
        #: queue query -> (epoch marks, resume key) of its labelled prefix; see ``_prefix_queue``.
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
    ) -> LabelStore:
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

    def __enter__(self) -> LabelStore:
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
            raise NotFoundError(f"candidate {_hex(candidate_id)} is not in {self.path}")

    def _write(self, fn: Callable[[sqlite3.Connection], T]) -> T:
        with self._lock:
            try:
                return write(self._conn, fn, self.path, self._patience)
            except sqlite3.IntegrityError as error:
                raise StoreError(f"{self.path}: write refused by the database ({error})") from None

    # ----------------------------------------------------------------------------- scenes

    def add_scene(self, scene: Scene) -> str:
        """Record ``scene`` (idempotent); a known scene seen at a new path gets the new path.

        Returns ``scene.scene_id``.
        """
        row = _scene_row(scene)
        self._write(lambda conn: _upsert_scene(conn, row))
        return scene.scene_id

    def scene(self, scene_id: str) -> SceneRecord:
        """The scene ``scene_id``; raises :class:`NotFoundError`."""
        sql = f"SELECT {_SCENE_COLUMNS} FROM scenes WHERE scene_id = ?"
        return _scene_record(self._read_one(sql, (scene_id,), f"scene {scene_id!r}"))

    def scenes(self) -> list[SceneRecord]:
        """All scenes, in the order they were added."""
        return [
            _scene_record(r) for r in self._read(f"SELECT {_SCENE_COLUMNS} FROM scenes ORDER BY added_at, scene_id")
        ]

    def missing_scenes(self) -> list[SceneRecord]:
        """Scenes whose recorded path no longer exists (candidates for :meth:`relink`)."""
        return [s for s in self.scenes() if not s.path.exists()]

    def relink(self, directory: Path | str) -> list[RelinkResult]:
        """Find moved scene files under ``directory`` by content hash and record their new paths.

        Only scenes whose recorded path is missing are looked for. A file is hashed only when its
        size (if recorded) or else its suffix matches a missing scene. Multi-capture archives and
        folders are matched through ``store.read.find_scenes``.
        Returns the scenes relinked; the rest of :meth:`missing_scenes` are still missing.
        """
        from store.db.relink import find_moved

        directory = Path(directory)
        if not directory.is_dir():
            raise NotFoundError(f"{directory}: not a folder")
        found = find_moved(self.missing_scenes(), directory)
        if found:

            def update(conn: sqlite3.Connection) -> None:
                conn.executemany(
                    "UPDATE scenes SET path = ? WHERE scene_id = ?", [(str(r.new_path), r.scene_id) for r in found]
                )

            self._write(update)
        return found

    # ----------------------------------------------------------------------------- candidates

    def add_candidates(self, candidates: Candidates, source: str = "sampler") -> int:
        """Upsert ``candidates`` by id (idempotent) into their scene, which must be known.

        Geometry of an existing id is replaced by the new values; its labels stay attached.
        ``source``: ``sampler``, or ``pick`` for a candidate made from a robot's logged pose (no
        sampler parameters; a sampled candidate of the same id later takes it over).
        Returns the number of candidates that were new. Raises :class:`NotFoundError` for an
        unknown scene and :class:`StoreError` for an id already used by another scene.
        """
        self.scene(candidates.scene_id)
        if len(candidates) == 0:
            return 0
        insert = _candidate_upsert(candidates, source)
        return self._write(insert)

    def candidates_for_scene(self, scene_id: str) -> Candidates:
        """All candidates of ``scene_id`` ordered by id, with the latest sampler parameters used.

        Raises :class:`NotFoundError` for an unknown scene (a known scene may have none).
        """
        self.scene(scene_id)
        columns = ", ".join(GEOMETRY_COLUMNS)
        with self._lock:
            ids = self._conn.execute("SELECT id FROM candidates WHERE scene_id = ? ORDER BY id", (scene_id,)).fetchall()
            rows = self._conn.execute(
                f"SELECT {columns} FROM candidates WHERE scene_id = ? ORDER BY id", (scene_id,)
            ).fetchall()
            sampler_rows = self._conn.execute(
                "SELECT p.params FROM sampler_params p WHERE p.id = "
                "(SELECT max(sampler_id) FROM candidates WHERE scene_id = ?)",
                (scene_id,),
            ).fetchall()
        sampler = json.loads(sampler_rows[0][0]) if sampler_rows else {}
        if not ids:
            return Candidates.empty(scene_id, sampler)
        g = np.array(rows, dtype=np.float64).astype(np.float32)
        n = len(g)
        return Candidates(
            ids=np.array(ids, dtype=np.int64).reshape(n),
            contacts_uv=g[:, 0:4].reshape(n, 2, 2),
            contacts_m=g[:, 4:10].reshape(n, 2, 3),
            center_uv=g[:, 10:12].copy(),
            center_m=g[:, 12:15].copy(),
            angle_rad=g[:, 15].copy(),
            width_m=g[:, 16].copy(),
            width_px=g[:, 17].copy(),
            finger_px=g[:, 18].copy(),
            quality=g[:, 19].copy(),
            scene_id=scene_id,
            sampler=sampler,
        )

    def candidate_scene(self, candidate_id: int) -> str:
        """The scene id of candidate ``candidate_id``; raises :class:`NotFoundError`."""
        sql = "SELECT scene_id FROM candidates WHERE id = ?"
        return str(self._read_one(sql, (int(candidate_id),), f"candidate {_hex(candidate_id)}")[0])

    # ----------------------------------------------------------------------------- labels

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
        rows = list(_rows(ids.tolist(), labels.tolist(), operator, created_at, source, model_version))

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
            return _append_undo(conn, int(row[1]), operator, source, int(row[0]))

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
            return _append_undo(conn, int(row[0]), str(row[1]), source, int(event_id))

        return self._write(undo)

    # ----------------------------------------------------------------------------- leases

    def claim(self, candidate_ids: Sequence[int], holder: str, ttl_s: float = LEASE_S) -> int | None:
        """Lease to ``holder`` the first of ``candidate_ids`` (in the order given) that nobody has
        labelled and no other holder's live lease holds; returns it, or None when there is none.

        One write transaction, so two holders (in one process or several) never get the same
        candidate while both leases live. On success the holder's other leases are released
        (a tab shows one candidate); expired leases of anyone are dropped.
        """
        ids = [int(i) for i in candidate_ids]
        if not holder:
            raise LabelError("lease holder: expected a non-empty name")

        def take(conn: sqlite3.Connection) -> int | None:
            now = time.time()
            conn.execute("DELETE FROM leases WHERE expires_at <= ?", (now,))
            for start in range(0, len(ids), CLAIM_CHUNK):
                row = conn.execute(
                    "SELECT j.value FROM json_each(?) j WHERE NOT EXISTS (SELECT 1 FROM leases l"
                    " WHERE l.candidate_id = j.value AND l.holder != ?) AND NOT EXISTS (SELECT 1 FROM"
                    " effective_label_events e WHERE e.candidate_id = j.value) ORDER BY j.key LIMIT 1",
                    (json.dumps(ids[start : start + CLAIM_CHUNK]), holder),
                ).fetchone()
                if row is not None:
                    conn.execute("DELETE FROM leases WHERE holder = ?", (holder,))
                    conn.execute(
                        "INSERT INTO leases (candidate_id, holder, expires_at) VALUES (?, ?, ?)",
                        (int(row[0]), holder, now + ttl_s),
                    )
                    return int(row[0])
            return None

        return self._write(take)

    def renew(self, holders: Sequence[str], ttl_s: float = LEASE_S) -> int:
        """Extend the leases of ``holders`` (tabs still open) by ``ttl_s`` from now; returns how many."""
        if not holders:
            return 0

        def extend(conn: sqlite3.Connection) -> int:
            return conn.execute(
                "UPDATE leases SET expires_at = ? WHERE holder IN (SELECT value FROM json_each(?))",
                (time.time() + ttl_s, json.dumps(list(holders))),
            ).rowcount

        return self._write(extend)

    def release(self, holder: str) -> None:
        """Give back ``holder``'s leases (a tab closed or left the shared queue)."""
        self._write(lambda conn: conn.execute("DELETE FROM leases WHERE holder = ?", (holder,)))

    def leases(self) -> dict[int, str]:
        """Live leases: candidate id -> holder."""
        return dict(self._read("SELECT candidate_id, holder FROM leases WHERE expires_at > ?", (time.time(),)))

    # ----------------------------------------------------------------------------- changes

    def data_version(self) -> int:
        """SQLite's ``data_version``: changes whenever another connection (process) commits."""
        with self._lock:
            return int(self._conn.execute("PRAGMA data_version").fetchone()[0])

    def last_event_id(self) -> int:
        """The id of the newest label event (0 for none): a change means labels changed."""
        return int(self._read("SELECT coalesce(max(id), 0) FROM label_events")[0][0])

    def event(self, event_id: int) -> LabelEvent:
        """The label event ``event_id``; raises :class:`NotFoundError`."""
        sql = f"SELECT {_EVENT_COLUMNS} FROM label_events WHERE id = ?"
        return _event(self._read_one(sql, (int(event_id),), f"label event {event_id}"))

    def events(self, candidate_id: int | None = None, operator: str | None = None) -> list[LabelEvent]:
        """The full history (undo events included), oldest first, optionally for one candidate/operator."""
        where, params = _where(
            ("candidate_id", None if candidate_id is None else int(candidate_id)), ("operator", operator)
        )
        rows = self._read(f"SELECT {_EVENT_COLUMNS} FROM label_events {where} ORDER BY id", params)
        return [_event(r) for r in rows]

    def recent_events(self, operator: str, limit: int = 10) -> list[LabelEvent]:
        """``operator``'s last ``limit`` effective labels (not undone, no undo events), newest first."""
        rows = self._read(
            f"SELECT {_EVENT_COLUMNS} FROM effective_label_events WHERE operator = ? ORDER BY id DESC LIMIT ?",
            (operator, int(limit)),
        )
        return [_event(r) for r in rows]

    def current_labels(self, scene_id: str | None = None, operator: str | None = None) -> dict[int, str]:
        """Candidate id -> current label, from the views over the events.

        With ``operator``: that operator's latest effective label (``feasible`` / ``infeasible`` /
        ``skip``). Without: the overall label combining every operator's current label, where skips
        are no opinion: ``feasible`` or ``infeasible`` when all opinions agree, ``disputed``
        (:data:`store.db.records.DISPUTED`) when they differ, ``skip`` when all operators skipped.
        Training should keep only ``feasible`` / ``infeasible``.
        """
        params = {"scene": scene_id, "operator": operator}
        if scene_id is None:
            if operator is None:
                return dict(self._read("SELECT candidate_id, label FROM candidate_labels", params))
            return dict(
                self._read("SELECT candidate_id, label FROM operator_labels WHERE operator = :operator", params)
            )
        # one scene: the same definitions as the views, over that scene's events only (fast)
        per_operator = _latest_in_scene("e.candidate_id, e.operator, e.label", operator, "e.candidate_id, e.operator")
        if operator is not None:
            return {r[0]: r[2] for r in self._read(per_operator, params)}
        return dict(
            self._read(
                f"SELECT candidate_id, CASE WHEN sum(label = 'feasible') > 0 AND sum(label = 'infeasible') > 0"
                f" THEN '{DISPUTED}' WHEN sum(label = 'feasible') > 0 THEN 'feasible'"
                f" WHEN sum(label = 'infeasible') > 0 THEN 'infeasible' ELSE 'skip' END"
                f" FROM ({per_operator}) GROUP BY candidate_id",
                params,
            )
        )

    def latest_events(self, scene_id: str, operator: str | None = None) -> dict[int, LabelEvent]:
        """Candidate id -> its latest effective label event in ``scene_id`` (of any operator, or one).

        For showing who labelled a candidate last, from which source, with which model shown.
        """
        columns = ", ".join(f"e.{c.strip()}" for c in _EVENT_COLUMNS.split(","))
        rows = self._read(
            _latest_in_scene(columns, operator, "e.candidate_id"), {"scene": scene_id, "operator": operator}
        )
        return {r[1]: _event(r[:-1]) for r in rows}

    def operator_labels(self, candidate_id: int) -> dict[str, str]:
        """Operator -> current label of one candidate (empty when nobody has labelled it)."""
        return dict(
            self._read("SELECT operator, label FROM operator_labels WHERE candidate_id = ?", (int(candidate_id),))
        )

    def disagreements(self, scene_id: str | None = None) -> list[Disagreement]:
        """Candidates whose operators' current labels differ (``feasible`` against ``infeasible``)."""
        where = "WHERE scene_id = ?" if scene_id else ""
        rows = self._read(
            f"SELECT candidate_id, scene_id, operator, label FROM label_disagreements {where}"
            " ORDER BY candidate_id, operator",
            (scene_id,) if scene_id else (),
        )
        grouped: dict[int, Disagreement] = {}
        for candidate_id, scene, operator, label in rows:
            grouped.setdefault(candidate_id, Disagreement(candidate_id, scene, {})).labels[operator] = label
        return list(grouped.values())

    def operators(self) -> list[str]:
        """Every operator who has appended a label event, sorted."""
        return [r[0] for r in self._read("SELECT DISTINCT operator FROM label_events ORDER BY operator")]

    # ----------------------------------------------------------------------------- predictions and queue

    def add_predictions(
        self,
        model_version: str,
        ids: np.ndarray,
        scores: np.ndarray,
        approach: np.ndarray | None = None,
    ) -> int:
        """Store (replace) ``model_version``'s scores for candidates ``ids``.

        ids: (N,) int64 candidate ids; scores: (N,) float in [0, 1]; approach: optional (N, 3)
        unit approach vectors, camera frame. Returns N.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        scores = np.asarray(scores, dtype=np.float64).reshape(-1)
        if scores.shape != ids.shape:
            raise ValueError(f"scores: expected shape {ids.shape}, got {scores.shape}")
        if not (np.isfinite(scores) & (scores >= 0) & (scores <= 1)).all():
            raise ValueError("scores: expected finite values in [0, 1]")
        if approach is None:
            xyz: list[Any] = [None, None, None]
        else:
            approach = np.asarray(approach, dtype=np.float64)
            if approach.shape != (len(ids), 3):
                raise ValueError(f"approach: expected shape ({len(ids)}, 3), got {approach.shape}")
            xyz = approach.T.tolist()
        if not model_version:
            raise ValueError("model_version: expected a non-empty name")
        created_at = utc_now()
        rows = list(_rows(ids.tolist(), model_version, scores.tolist(), *xyz, created_at))

        def upsert(conn: sqlite3.Connection) -> int:
            try:
                conn.executemany(
                    "INSERT INTO predictions (candidate_id, model_version, score, approach_x, approach_y, approach_z,"
                    " created_at) VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (candidate_id, model_version) DO UPDATE SET"
                    " score = excluded.score, approach_x = excluded.approach_x, approach_y = excluded.approach_y,"
                    " approach_z = excluded.approach_z, created_at = excluded.created_at",
                    rows,
                )
            except sqlite3.IntegrityError:
                raise NotFoundError(f"add_predictions: some candidate ids are not in {self.path}") from None
            _bump_epoch(conn, f"predictions:{model_version}")
            return len(rows)

        return self._write(upsert)

    def predictions(self, model_version: str, scene_id: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``model_version``'s predictions, ordered by candidate id.

        Returns ids (N,) int64, scores (N,) float32, approach (N, 3) float32 (NaN where not stored).
        """
        scene_filter = " AND candidate_id IN (SELECT id FROM candidates WHERE scene_id = ?)" if scene_id else ""
        params: tuple[Any, ...] = (model_version, scene_id) if scene_id else (model_version,)
        with self._lock:
            ids = self._conn.execute(
                f"SELECT candidate_id FROM predictions WHERE model_version = ?{scene_filter} ORDER BY candidate_id",
                params,
            ).fetchall()
            values = self._conn.execute(
                f"SELECT score, approach_x, approach_y, approach_z FROM predictions WHERE model_version = ?{scene_filter}"
                " ORDER BY candidate_id",
                params,
            ).fetchall()
        v = np.array(values, dtype=np.float64).reshape(-1, 4)  # None -> nan
        return np.array(ids, dtype=np.int64).reshape(-1), v[:, 0].astype(np.float32), v[:, 1:].astype(np.float32)

    def latest_model_version(self) -> str | None:
        """The model version whose predictions were stored last, or None."""
        rows = self._read("SELECT model_version FROM predictions ORDER BY created_at DESC LIMIT 1")
        return rows[0][0] if rows else None

    def queue(
        self,
        operator: str,
        order: QueueOrder = "uncertain",
        limit: int = 50,
        scene_id: str | None = None,
        model_version: str | None = None,
        seed: int | None = None,
        overlap: bool = True,
    ) -> list[int]:
        """The next ``limit`` candidate ids for ``operator`` to label, best first.

        A candidate is in the queue while ``operator`` has no current label on it; a ``skip``
        counts as a label (the operator has seen it), so an undone skip returns to the queue.
        With ``overlap`` (the default) other operators' labels do not remove a candidate, so
        several operators label the same grasps and :meth:`disagreements` compares them; with
        ``overlap=False`` a candidate anyone has labelled is left out (each grasp is labelled
        once, the fastest way to a target count). Two operators asking at the same moment may
        get the same candidates; both labels are kept.

        order:
        - ``uncertain``: score of ``model_version`` (default: the latest with predictions) nearest
          0.5 first; candidates without a prediction of that model are left out.
        - ``score``: highest score first.
        - ``random``: a seeded random order (``seed``; None: a new one each call). Ids are hashes,
          so the walk from a seeded start through the id order is a random order of the grasps.
        - ``scene``: scene by scene in the order added, highest sampler quality first.
        With no predictions at all, ``uncertain`` and ``score`` fall back to sampler quality.
        ``scene_id`` restricts the queue to one scene.
        """
        operator = check_label_fields(LABELS[0], operator, "human")
        if limit <= 0:
            return []
        if order not in ("uncertain", "score", "random", "scene"):
            raise ValueError(f"order: expected uncertain, score, random or scene, got {order!r}")
        if scene_id is not None:
            self.scene(scene_id)
        with self._lock:
            if order in ("uncertain", "score"):
                version = model_version or self.latest_model_version()
                if version is None:
                    return self._prefix_queue(queue_sql.by_quality(scene_id, overlap), operator, limit, scene_id, None)
                if scene_id is not None:
                    sql = queue_sql.by_prediction_in_scene(order, overlap)
                    return self._ids(sql, operator, limit, scene_id, {"model_version": version})
                return self._prefix_queue(queue_sql.by_prediction(order, overlap), operator, limit, None, version)
            if order == "random":
                start = int(np.random.default_rng(seed).integers(np.iinfo(np.int64).min, np.iinfo(np.int64).max))
                ids = self._ids(
                    queue_sql.from_id(scene_id, wrapped=False, overlap=overlap),
                    operator,
                    limit,
                    scene_id,
                    {"k2": start},
                )
                if len(ids) < limit:
                    sql = queue_sql.from_id(scene_id, wrapped=True, overlap=overlap)
                    ids += self._ids(sql, operator, limit - len(ids), scene_id, {"k2": start})
                return ids
            ids = []
            for sid in [scene_id] if scene_id else [s.scene_id for s in self.scenes()]:  # a loop over scenes
                ids += self._prefix_queue(queue_sql.by_quality(sid, overlap), operator, limit - len(ids), sid, None)
                if len(ids) >= limit:
                    break
            return ids

    def _ids(
        self, sql: str, operator: str, limit: int, scene_id: str | None, extra: dict[str, Any] | None = None
    ) -> list[int]:
        params = {"operator": operator, "limit": limit, "scene": scene_id, **(extra or {})}
        return [r[0] for r in self._conn.execute(sql, params).fetchall()]

    def _prefix_queue(
        self, sql: str, operator: str, limit: int, scene_id: str | None, model_version: str | None
    ) -> list[int]:
        """Run a keyed queue query from where ``operator``'s labelled prefix of it ended last time.

        Labels are only ever added, so candidates before the first unlabelled one stay labelled;
        the remembered start is dropped when an undo, new predictions of ``model_version`` or new
        candidates (for the quality orders) may have changed the order or the prefix, as
        counted in the ``epochs`` table by every writer process.
        """
        names = ["undo", f"predictions:{model_version}" if model_version else "candidates"]
        marks = tuple(self._conn.execute("SELECT name, value FROM epochs WHERE name IN (?, ?)", names).fetchall())
        cache_key = (sql, operator, scene_id, model_version)
        cached = self._queue_starts.get(cache_key)
        k1, k2 = cached[1] if cached and cached[0] == marks else (-math.inf, np.iinfo(np.int64).min)
        params = {"operator": operator, "limit": limit, "scene": scene_id, "model_version": model_version}
        rows = self._conn.execute(sql, {**params, "k1": k1, "k2": k2}).fetchall()
        start = (rows[0][1], rows[0][0]) if rows else (math.inf, np.iinfo(np.int64).max)
        self._queue_starts[cache_key] = (marks, start)
        return [r[0] for r in rows]

    # ----------------------------------------------------------------------------- models, picks, exports

    def add_model(self, model: ModelRecord) -> ModelRecord:
        """Record a trained model (its version must be new); returns it with ``created_at`` set."""
        created_at = model.created_at or utc_now()
        row = (
            model.version,
            model.checkpoint_path,
            model.sha256,
            _dumps(model.config),
            _dumps(model.metrics),
            model.parent_version,
            created_at,
        )

        def insert(conn: sqlite3.Connection) -> None:
            if conn.execute("SELECT 1 FROM models WHERE version = ?", (model.version,)).fetchone():
                raise StoreError(f"model {model.version!r} is already in {self.path}; give the new one another version")
            if (
                model.parent_version
                and not conn.execute("SELECT 1 FROM models WHERE version = ?", (model.parent_version,)).fetchone()
            ):
                raise NotFoundError(f"parent model {model.parent_version!r} is not in {self.path}")
            conn.execute(
                "INSERT INTO models (version, checkpoint_path, sha256, config, metrics, parent_version, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                row,
            )

        self._write(insert)
        return self.model(model.version)

    def model(self, version: str) -> ModelRecord:
        """The model ``version``; raises :class:`NotFoundError`."""
        sql = f"SELECT {_MODEL_COLUMNS} FROM models WHERE version = ?"
        return _model_record(self._read_one(sql, (version,), f"model {version!r}"))

    def models(self) -> list[ModelRecord]:
        """All models, oldest first."""
        return [_model_record(r) for r in self._read(f"SELECT {_MODEL_COLUMNS} FROM models ORDER BY created_at")]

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
        where, params = _where(("candidate_id", None if candidate_id is None else int(candidate_id)))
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
        ``picks`` and their robot label events (:mod:`store.db.picks`). All or nothing; returns
        (attempts inserted, duplicates: attempts stored already, inserted ones on a stored candidate)."""
        rows = [_scene_row(s) for s in scenes]
        writes = [_candidate_upsert(c) for c in candidates if len(c)]
        writes += [_candidate_upsert(c, "pick") for c in pick_candidates if len(c)]

        def insert(conn: sqlite3.Connection) -> tuple[int, int, int]:
            for row in rows:
                _upsert_scene(conn, row)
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
        """Imported (and recorded) pick attempts, oldest first, filtered (:func:`store.db.picks.select_attempts`)."""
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
        """Success rates of the attempts (:func:`store.db.picks.stats`)."""
        with self._lock:
            return picks_sql.stats(self._conn)

    def robot_agreement(self) -> dict[str, Any]:
        """Operators against the robot on the same candidates (:func:`store.db.picks.robot_agreement`)."""
        with self._lock:
            return picks_sql.robot_agreement(self._conn)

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

    # ----------------------------------------------------------------------------- JSON Lines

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

    # ----------------------------------------------------------------------------- stats

    def stats(self, target: int = 24000) -> dict[str, Any]:
        """Counts for ``binpick db stats``.

        Keys: ``scenes``, ``candidates``, ``label_events`` (``total``, ``undo``, ``by_source``,
        ``by_operator``), ``labelled_candidates`` (candidates with at least one current
        feasible/infeasible label), ``labels`` (overall label -> candidates), ``disagreements``,
        ``agreement`` (``candidates`` with opinions of two or more operators, how many of them
        ``agreeing``, ``fraction``), ``robot_agreement`` (operators against the robot's pick
        outcomes on the same candidates: :func:`store.db.picks.robot_agreement`), ``labelled_by_operator`` (current feasible/infeasible labels),
        ``skipped_by_operator`` (current skips): the definitions of :mod:`annotator.progress` (README, *Counts*),
        ``progress`` (``target``, ``labelled``, ``fraction``), ``predictions`` (model version ->
        count), ``models``, ``picks`` (``total``, ``success``), ``exports``, ``schema_version``,
        ``labels_not_sampled``: labelled candidates (a current feasible / infeasible label) that the
        latest sampling of their scene did not find again (their sampler parameters are not the
        scene's newest; made before a sampler or guard change: still labels, still shown).
        """
        with self._lock:
            one = lambda sql: self._conn.execute(sql).fetchone()[0]  # noqa: E731
            by = lambda sql: dict(self._conn.execute(sql).fetchall())  # noqa: E731
            rows = self._conn.execute(
                "SELECT label, n_feasible + n_infeasible >= 2, count(*) FROM candidate_labels GROUP BY 1, 2"
            ).fetchall()
            overall: dict[str, int] = {}
            for lab, _, n in rows:
                overall[lab] = overall.get(lab, 0) + n
            labelled = sum(n for lab, n in overall.items() if lab != "skip")
            several = sum(n for _, multiple, n in rows if multiple)
            agreeing = several - overall.get(DISPUTED, 0)
            result = {
                "scenes": one("SELECT count(*) FROM scenes"),
                "candidates": one("SELECT count(*) FROM candidates"),
                "label_events": {
                    "total": one("SELECT count(*) FROM label_events"),
                    "undo": one("SELECT count(*) FROM label_events WHERE undoes_event_id IS NOT NULL"),
                    "by_source": by("SELECT source, count(*) FROM label_events GROUP BY source ORDER BY source"),
                    "by_operator": by(
                        "SELECT operator, count(*) FROM label_events GROUP BY operator ORDER BY operator"
                    ),
                },
                "labelled_candidates": labelled,
                "labels": {lab: overall.get(lab, 0) for lab in ("feasible", "infeasible", DISPUTED, "skip")},
                "disagreements": overall.get(DISPUTED, 0),
                "agreement": {
                    "candidates": several,
                    "agreeing": agreeing,
                    "fraction": round(agreeing / several, 4) if several else None,
                },
                "labelled_by_operator": by(
                    "SELECT operator, count(*) FROM operator_labels WHERE label != 'skip' GROUP BY operator"
                    " ORDER BY operator"
                ),
                "skipped_by_operator": by(
                    "SELECT operator, count(*) FROM operator_labels WHERE label = 'skip' GROUP BY operator"
                    " ORDER BY operator"
                ),
                "progress": {
                    "target": int(target),
                    "labelled": labelled,
                    "fraction": round(labelled / target, 4) if target > 0 else None,
                },
                "predictions": by(
                    "SELECT model_version, count(*) FROM predictions GROUP BY model_version ORDER BY model_version"
                ),
                "models": one("SELECT count(*) FROM models"),
                "picks": {
                    "total": one("SELECT count(*) FROM picks"),
                    "success": one("SELECT coalesce(sum(success), 0) FROM picks"),
                },
                "robot_agreement": picks_sql.robot_agreement(self._conn),
                "exports": one("SELECT count(*) FROM exports"),
                "labels_not_sampled": one(
                    "SELECT count(*) FROM candidate_labels l JOIN candidates c ON c.id = l.candidate_id"
                    " WHERE l.label != 'skip' AND c.sampler_id <"
                    " (SELECT max(c2.sampler_id) FROM candidates c2 WHERE c2.scene_id = c.scene_id)"
                ),
                "schema_version": one("PRAGMA user_version"),
            }
        return result


_SCENE_COLUMNS = "scene_id, path, format, content_hash, capture, camera, width, height, size_bytes, added_at"
_MODEL_COLUMNS = "version, checkpoint_path, sha256, config, metrics, parent_version, created_at"


def _scene_row(scene: Scene) -> tuple:
    """The ``scenes`` row of ``scene`` (its path made absolute: found again from any working directory)."""
    source = scene.source
    path = Path(source.path).absolute()
    size = path.stat().st_size if path.is_file() else None
    return (
        scene.scene_id,
        str(path),
        source.format,
        source.content_hash,
        source.capture,
        _dumps(scene.camera.to_dict()),
        scene.width,
        scene.height,
        size,
        utc_now(),
    )


def _upsert_scene(conn: sqlite3.Connection, row: tuple) -> None:
    """Insert a :func:`_scene_row` (inside the caller's write); a known scene takes the new path."""
    conn.execute(
        "INSERT INTO scenes (scene_id, path, format, content_hash, capture, camera, width, height,"
        " size_bytes, added_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
        " ON CONFLICT (scene_id) DO UPDATE SET path = excluded.path, size_bytes = excluded.size_bytes",
        row,
    )


def _candidate_upsert(candidates: Candidates, source: str = "sampler") -> Callable[[sqlite3.Connection], int]:
    """The write that upserts ``candidates`` (checked here, before any transaction): returns how
    many were new. ``source`` ``pick``: no sampler parameters, and an id already stored keeps its row."""
    if source not in ("sampler", "pick"):
        raise StoreError(f"candidate source: expected sampler or pick, got {source!r}")
    geometry = _geometry_matrix(candidates)
    if not np.isfinite(geometry).all():
        bad = int(np.flatnonzero(~np.isfinite(geometry).all(axis=1))[0])
        raise StoreError(f"candidates of {candidates.scene_id!r}: row {bad} has a non-finite value")
    try:
        params = _dumps(candidates.sampler)
    except (TypeError, ValueError) as error:
        raise StoreError(f"candidates of {candidates.scene_id!r}: sampler parameters are not JSON ({error})") from None
    params_hash = hashlib.sha256(params.encode()).hexdigest()
    ids = candidates.ids.astype(np.int64)
    scene_id = candidates.scene_id
    columns = ", ".join(GEOMETRY_COLUMNS)
    updates = ", ".join(f"{c} = excluded.{c}" for c in (*GEOMETRY_COLUMNS, "sampler_id", "source"))
    conflict = (
        "DO NOTHING" if source == "pick" else f"DO UPDATE SET {updates} WHERE candidates.scene_id = excluded.scene_id"
    )
    sql = (
        f"INSERT INTO candidates (id, scene_id, sampler_id, source, {columns})"
        f" VALUES (?, ?, ?, ?, {', '.join('?' * len(GEOMETRY_COLUMNS))}) ON CONFLICT (id) {conflict}"
    )

    def upsert(conn: sqlite3.Connection) -> int:
        sampler_id = None
        if source == "sampler":
            conn.execute("INSERT OR IGNORE INTO sampler_params (sha256, params) VALUES (?, ?)", (params_hash, params))
            sampler_id = conn.execute("SELECT id FROM sampler_params WHERE sha256 = ?", (params_hash,)).fetchone()[0]
        before = conn.execute("SELECT count(*) FROM candidates WHERE scene_id = ?", (scene_id,)).fetchone()[0]
        conn.executemany(sql, _rows(ids.tolist(), scene_id, sampler_id, source, *geometry.T.tolist()))
        after = conn.execute("SELECT count(*) FROM candidates WHERE scene_id = ?", (scene_id,)).fetchone()[0]
        foreign = conn.execute(
            "SELECT count(*) FROM candidates WHERE id IN (SELECT value FROM json_each(?)) AND scene_id != ?",
            (json.dumps(ids.tolist()), scene_id),
        ).fetchone()[0]
        if foreign:
            raise StoreError(f"candidates of {scene_id!r}: {foreign} id(s) already belong to another scene")
        _bump_epoch(conn, "candidates")
        return int(after - before)

    return upsert


def _scene_record(row: Sequence[Any]) -> SceneRecord:
    return SceneRecord(row[0], Path(row[1]), row[2], row[3], row[4], json.loads(row[5]), *row[6:])


def _model_record(row: Sequence[Any]) -> ModelRecord:
    return ModelRecord(row[0], row[1], row[2], json.loads(row[3]), json.loads(row[4]), row[5], row[6])


def _hex(candidate_id: int) -> str:
    return str(id_to_hex(int(candidate_id)))


def _where(*terms: tuple[str, Any]) -> tuple[str, tuple[Any, ...]]:
    used = [(column, value) for column, value in terms if value is not None]
    if not used:
        return "", ()
    return "WHERE " + " AND ".join(f"{column} = ?" for column, _ in used), tuple(v for _, v in used)


def _append_undo(conn: sqlite3.Connection, candidate_id: int, operator: str, source: str, event_id: int) -> LabelEvent:
    """Append (inside the caller's write) the undo event that cancels event ``event_id``."""
    values = (candidate_id, UNDO, operator, utc_now(), source, None, None, None, event_id)
    cursor = conn.execute(
        "INSERT INTO label_events (candidate_id, label, operator, created_at, source, model_version, note,"
        " failure_cause, undoes_event_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        values,
    )
    return LabelEvent(int(cursor.lastrowid or 0), *values)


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


class _Guard:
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


class _RolledBack(Exception):
    """Raised inside a write transaction to roll it back on purpose (a dry run)."""

    def __init__(self, result: ImportResult) -> None:
        super().__init__("dry run")
        self.result = result


def _rows(*columns: Any) -> Iterable[tuple]:
    """Row tuples for ``executemany`` from columns: lists (one value per row) or scalars (repeated).

    The rows are zipped in C; no Python loop runs per candidate.
    """
    lengths = {len(c) for c in columns if isinstance(c, list)}
    assert len(lengths) == 1, f"expected list columns of one length, got lengths {lengths}"
    # strict=False: the repeated scalars are endless; the list columns have one length (above)
    return zip(*(c if isinstance(c, list) else itertools.repeat(c) for c in columns), strict=False)


def _bump_epoch(conn: sqlite3.Connection, name: str) -> None:
    conn.execute(
        "INSERT INTO epochs (name, value) VALUES (?, 1) ON CONFLICT (name) DO UPDATE SET value = value + 1", (name,)
    )
