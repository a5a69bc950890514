"""Trained models (the ``models`` table): version, checkpoint, metrics and the parent it was fine-tuned from."""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from typing import Any

from store.db.connection import utc_now
from store.db.core import StoreCore, dumps
from store.db.errors import NotFoundError, StoreError
from store.db.records import ModelRecord

MODEL_COLUMNS = "version, checkpoint_path, sha256, config, metrics, parent_version, created_at"


class ModelMixin(StoreCore):
    """:class:`store.db.LabelStore`'s models."""

    def add_model(self, model: ModelRecord) -> ModelRecord:
        """Record a trained model (its version must be new); returns it with ``created_at`` set."""
        created_at = model.created_at or utc_now()
        row = (
            model.version,
            model.checkpoint_path,
            model.sha256,
            dumps(model.config),
            dumps(model.metrics),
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
        sql = f"SELECT {MODEL_COLUMNS} FROM models WHERE version = ?"
        return model_record(self._read_one(sql, (version,), f"model {version!r}"))

    def models(self) -> list[ModelRecord]:
        """All models, oldest first."""
        return [model_record(r) for r in self._read(f"SELECT {MODEL_COLUMNS} FROM models ORDER BY created_at")]


def model_record(row: Sequence[Any]) -> ModelRecord:
    """A ``models`` row (:data:`MODEL_COLUMNS`) as a :class:`ModelRecord`."""
    return ModelRecord(row[0], row[1], row[2], json.loads(row[3]), json.loads(row[4]), row[5], row[6])
