"""Model predictions of candidates (the ``predictions`` table): one score per candidate and model version.

Each row also keeps the queue keys of :mod:`store.db.queue_sql` (``uncertainty``, ``neg_score``,
computed by the schema) and optionally the predicted approach vector (camera frame).
"""

from __future__ import annotations

import sqlite3
from typing import Any

import numpy as np

from store.db.connection import utc_now
from store.db.core import StoreCore, bump_epoch, rows_of
from store.db.errors import NotFoundError


class PredictionMixin(StoreCore):
    """:class:`store.db.LabelStore`'s predictions."""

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
        rows = list(rows_of(ids.tolist(), model_version, scores.tolist(), *xyz, created_at))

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
            bump_epoch(conn, f"predictions:{model_version}")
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
