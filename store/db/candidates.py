"""Grasp candidates of the database (the ``candidates`` and ``sampler_params`` tables).

Candidates are upserted by their int64 id (:attr:`store.candidates.Candidates.ids`): geometry of
a known id is replaced, its labels stay attached. Each row keeps the sampler parameters it was
sampled with (deduplicated by their SHA-256 in ``sampler_params``).
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
from collections.abc import Callable

import numpy as np

from store.candidates import Candidates
from store.db.core import bump_epoch, dumps, hex_id, rows_of
from store.db.errors import StoreError
from store.db.scenes import SceneMixin

#: candidate geometry columns, in the order :func:`geometry_matrix` fills them.
GEOMETRY_COLUMNS: tuple[str, ...] = (
    "c1_u", "c1_v", "c2_u", "c2_v",
    "c1_x", "c1_y", "c1_z", "c2_x", "c2_y", "c2_z",
    "center_u", "center_v", "center_x", "center_y", "center_z",
    "angle_rad", "width_m", "width_px", "finger_px", "quality",
)  # fmt: skip


class CandidateMixin(SceneMixin):
    """:class:`store.db.LabelStore`'s candidates (each in a known scene)."""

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
        insert = candidate_upsert(candidates, source)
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
        return str(self._read_one(sql, (int(candidate_id),), f"candidate {hex_id(candidate_id)}")[0])


def geometry_matrix(candidates: Candidates) -> np.ndarray:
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


def candidate_upsert(candidates: Candidates, source: str = "sampler") -> Callable[[sqlite3.Connection], int]:
    """The write that upserts ``candidates`` (checked here, before any transaction): returns how
    many were new. ``source`` ``pick``: no sampler parameters, and an id already stored keeps its row."""
    if source not in ("sampler", "pick"):
        raise StoreError(f"candidate source: expected sampler or pick, got {source!r}")
    geometry = geometry_matrix(candidates)
    if not np.isfinite(geometry).all():
        bad = int(np.flatnonzero(~np.isfinite(geometry).all(axis=1))[0])
        raise StoreError(f"candidates of {candidates.scene_id!r}: row {bad} has a non-finite value")
    try:
        params = dumps(candidates.sampler)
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
        conn.executemany(sql, rows_of(ids.tolist(), scene_id, sampler_id, source, *geometry.T.tolist()))
        after = conn.execute("SELECT count(*) FROM candidates WHERE scene_id = ?", (scene_id,)).fetchone()[0]
        foreign = conn.execute(
            "SELECT count(*) FROM candidates WHERE id IN (SELECT value FROM json_each(?)) AND scene_id != ?",
            (json.dumps(ids.tolist()), scene_id),
        ).fetchone()[0]
        if foreign:
            raise StoreError(f"candidates of {scene_id!r}: {foreign} id(s) already belong to another scene")
        bump_epoch(conn, "candidates")
        return int(after - before)

    return upsert
