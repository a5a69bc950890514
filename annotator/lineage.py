"""The model lineage in the database: which checkpoint a retrain starts from, and registering
checkpoints (a version with its parent) in the ``models`` table."""

from __future__ import annotations

from pathlib import Path

from store.db import LabelStore, ModelRecord
from store.jsonio import json_safe
from store.scene import sha256_file


def latest_parent(store: LabelStore) -> Path | None:
    """The newest registered model whose checkpoint folder still exists, else the committed default."""
    from model.inference import DEFAULT_MODEL

    for model in reversed(store.models()):
        folder = Path(model.checkpoint_path)
        if (folder / "model.json").is_file():
            return folder
    return DEFAULT_MODEL if (DEFAULT_MODEL / "model.json").is_file() else None


def ensure_registered(store: LabelStore, folder: Path) -> str:
    """The version of the checkpoint ``folder`` (``annotator.cnn_scorer.model_version``), registered if new."""
    from model.checkpoint import model_version, read_meta

    version = model_version(folder)
    if version not in {m.version for m in store.models()}:
        meta = read_meta(folder)
        store.add_model(
            ModelRecord(
                version=version,
                checkpoint_path=str(folder.resolve()),
                sha256=sha256_file(folder / "model.safetensors"),
                config=json_safe({k: meta.get(k) for k in ("net", "crop", "gripper", "stages")}),
                metrics=json_safe(meta.get("metrics", {})),
            )
        )
    return version
