"""The labelling queue: which candidates an operator labels next (:meth:`QueueMixin.queue`).

The queries are :mod:`store.db.queue_sql`'s; this part runs them and remembers, per query, where
the labelled prefix of the queue ended, so asking again does not step over it again.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from store.db import queue_sql
from store.db.labels import check_label_fields
from store.db.predictions import PredictionMixin
from store.db.records import LABELS, QueueOrder
from store.db.scenes import SceneMixin


class QueueMixin(PredictionMixin, SceneMixin):
    """:class:`store.db.LabelStore`'s queue (over the scenes and the predictions)."""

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
