"""Scenes of the database (the ``scenes`` table): recording, listing, and finding moved files.

A scene's path is stored absolute, so a database is found again from any working directory;
:meth:`SceneMixin.relink` records the new path of a file that moved (matched by content hash).
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from store.db.connection import utc_now
from store.db.core import StoreCore, dumps
from store.db.errors import NotFoundError
from store.db.records import RelinkResult, SceneRecord
from store.scene import Scene

SCENE_COLUMNS = "scene_id, path, format, content_hash, capture, camera, width, height, size_bytes, added_at"


class SceneMixin(StoreCore):
    """:class:`store.db.LabelStore`'s scenes."""

    def add_scene(self, scene: Scene) -> str:
        """Record ``scene`` (idempotent); a known scene seen at a new path gets the new path.

        Returns ``scene.scene_id``.
        """
        row = scene_row(scene)
        self._write(lambda conn: upsert_scene(conn, row))
        return scene.scene_id

    def scene(self, scene_id: str) -> SceneRecord:
        """The scene ``scene_id``; raises :class:`NotFoundError`."""
        sql = f"SELECT {SCENE_COLUMNS} FROM scenes WHERE scene_id = ?"
        return scene_record(self._read_one(sql, (scene_id,), f"scene {scene_id!r}"))

    def scenes(self) -> list[SceneRecord]:
        """All scenes, in the order they were added."""
        return [scene_record(r) for r in self._read(f"SELECT {SCENE_COLUMNS} FROM scenes ORDER BY added_at, scene_id")]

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


def scene_row(scene: Scene) -> tuple:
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
        dumps(scene.camera.to_dict()),
        scene.width,
        scene.height,
        size,
        utc_now(),
    )


def upsert_scene(conn: sqlite3.Connection, row: tuple) -> None:
    """Insert a :func:`scene_row` (inside the caller's write); a known scene takes the new path."""
    conn.execute(
        "INSERT INTO scenes (scene_id, path, format, content_hash, capture, camera, width, height,"
        " size_bytes, added_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
        " ON CONFLICT (scene_id) DO UPDATE SET path = excluded.path, size_bytes = excluded.size_bytes",
        row,
    )


def scene_record(row: Sequence[Any]) -> SceneRecord:
    """A ``scenes`` row (:data:`SCENE_COLUMNS`) as a :class:`SceneRecord`."""
    return SceneRecord(row[0], Path(row[1]), row[2], row[3], row[4], json.loads(row[5]), *row[6:])
