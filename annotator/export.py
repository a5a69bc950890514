"""Export labelled grasps for training elsewhere: crops (.npz shards) or Cornell rectangles (text).

Both exports take the current labels under a :class:`annotator.labelled_data.LabelRule` (default:
human labels, disputed candidates left out), write into a temporary folder that is renamed to
``out`` only when complete, and are recorded in the database's ``exports`` table with the sha256
of their ``manifest.json`` (which holds the sha256 of every other file).

Crops (:func:`export_crops`), a folder that ``binpick train --stage 1 --data OUT`` reads as it is::

    meta.json                crop configuration, gripper (the dataset layout of model.data)
    manifest.json            provenance: database, label rule, model, scenes (path, content hash),
                             files with sha256 and row counts, the arrays below
    stage1/shard-00000.npz   crops float16 (N, C, S, S): depth around each grasp at a FIXED METRIC
                             scale (CropConfig.extent metres across at the grasp centre's depth),
                             rotated so the closing (jaw) axis is the crop's +x, normalised as in
                             model.crops (height above the grasp centre / depth_range_m, in [-1, 1],
                             holes = invalid_value); with crop.encoding "height+validity" (C = 2)
                             channel 1 is the share of valid depth under each crop pixel, in [0, 1]
                             label uint8 (N,) 1 = feasible; candidate_id int64 (N,);
                             candidate <U16 (N,) the id as 16 hex digits; scene <U (N,) scene id;
                             scene_hash <U64 (N,) sha256 of the scene's file; part <U (N,);
                             operator <U (N,) operators whose current label it is (comma-separated);
                             labelled_at <U (N,) UTC ISO time of the latest such label;
                             source <U (N,); center_uv float32 (N, 2) px; center_m float32 (N, 3)
                             camera frame, m; angle_rad float32 (N,); width_m float32 (N,);
                             crop_to_image float64 (N, 2, 3) crop pixel -> image pixel affine

Cornell rectangles (:func:`export_cornell`): per scene ``<scene>_cpos.txt`` (feasible) and
``<scene>_cneg.txt`` (infeasible; ``<scene>`` is the file's stem and the scene id), 4 lines ``x y`` per rectangle (x = column, y = row, image
pixels; vertex 0 -> 1 is the closing direction, length = opening width, 1 -> 2 the jaw, length =
finger size; :mod:`model.rectangles`), and ``manifest.json`` mapping each file to its scene (path,
content hash, image size, camera).
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from annotator.labelled_data import (
    LabelRule,
    TrainingLabels,
    labelled_scenes,
    scene_labelled_candidates,
    training_labels,
)
from model.crops import CropConfig, extract_crops
from model.rectangles import rectangles_from_candidates, rectangles_to_cornell, write_cornell
from model.shards import ShardWriter
from store.candidates import id_to_hex
from store.db import LabelStore
from store.errors import BinpickError, ConfigError
from store.jsonio import json_safe
from store.scene import sha256_file
from store.write import atomic_folder

FORMAT_CROPS = "binpick-labelled-crops"
FORMAT_CORNELL = "binpick-cornell-rectangles"
CROPS_VERSION = 2
"""2: crops are (N, C, S, S), C = the crop configuration's channels (1 height, or 2 height and
validity; ``manifest.crop.encoding`` says which); 1: always (N, 1, S, S), the height alone."""
CORNELL_VERSION = 1


class ExportError(BinpickError):
    """An export cannot be written: nothing labelled, a bad output folder, an unusable crop configuration."""


@dataclass
class ExportResult:
    """What an export wrote: the folder, its manifest, row count, files, the ``exports`` row id."""

    out: Path
    manifest: Path
    count: int
    files: list[dict[str, Any]]
    export_id: int
    sha256: str
    seconds: float
    counts: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return json_safe(
            {
                "out": str(self.out),
                "manifest": str(self.manifest),
                "count": self.count,
                "counts": self.counts,
                "files": self.files,
                "export_id": self.export_id,
                "manifest_sha256": self.sha256,
                "seconds": round(self.seconds, 3),
            }
        )


def export_crops(
    store: LabelStore,
    out: Path | str,
    crop: CropConfig,
    rule: LabelRule | None = None,
    scene_id: str | None = None,
    gripper: dict[str, Any] | None = None,
    model: dict[str, Any] | None = None,
    shard_size: int = 10_000,
    compress: bool = False,
    log: Callable[[str], None] | None = None,
) -> ExportResult:
    """Write the labelled crops of ``store`` (optionally of one scene) to the folder ``out``.

    crop: must have ``scale="metric"`` (crops of one fixed metric size; pixel-scaled crops change
    size with distance). gripper, model: provenance (a model's ``path`` and ``version``) written to
    the manifest. ``compress``: zip-deflate the shards (smaller, slower).
    """
    if crop.scale != "metric":
        raise ConfigError(
            f"crop configuration has scale {crop.scale!r}; the export needs a fixed metric scale (scale='metric')"
        )
    if shard_size < 1:
        raise ConfigError(f"shard_size must be >= 1, got {shard_size}")
    started = time.perf_counter()
    out = Path(out)
    _check_out(out)
    labels = _labels(store, rule, scene_id)
    with atomic_folder(out) as tmp:
        writer = ShardWriter(tmp / "stage1", shard_size, compress)
        scenes: list[dict[str, Any]] = []
        for item in labelled_scenes(store, labels):  # a loop over scenes
            cut = extract_crops(item.scene, item.candidates, crop)
            c, lab = item.candidates, item.labels
            n = len(c)
            writer.add(
                {
                    "crops": cut.images.astype(np.float16),
                    "label": lab.label.astype(np.uint8),
                    "candidate_id": c.ids.astype(np.int64),
                    "candidate": np.array(id_to_hex(c.ids), dtype="<U16"),
                    "scene": lab.scene_id.astype(str),
                    "scene_hash": np.full(n, item.record.content_hash, dtype="<U64"),
                    "part": np.full(n, item.record.path.stem),
                    "operator": lab.operators.astype(str),
                    "labelled_at": lab.labelled_at.astype(str),
                    "source": lab.sources.astype(str),
                    "center_uv": c.center_uv.astype(np.float32),
                    "center_m": c.center_m.astype(np.float32),
                    "angle_rad": c.angle_rad.astype(np.float32),
                    "width_m": c.width_m.astype(np.float32),
                    "crop_to_image": cut.crop_to_image.astype(np.float64),
                }
            )
            scenes.append(_scene_entry(item.record, lab))
            if log:
                log(f"{item.record.path}: {n} crops")
        files = [
            {"path": f"stage1/{path.name}", "sha256": sha256_file(path), "count": rows} for path, rows in writer.close()
        ]
        meta = {
            "crop": crop.to_dict(),
            "gripper": gripper or {},
            "parts": sorted({s["part"] for s in scenes}),
            "seed": None,
            "source": "binpick export",
        }
        _write_json(tmp / "meta.json", meta)
        files.insert(0, {"path": "meta.json", "sha256": sha256_file(tmp / "meta.json"), "count": None})
        manifest = {
            "format": FORMAT_CROPS,
            "version": CROPS_VERSION,
            **_provenance(store, labels, scene_id),
            "crop": crop.to_dict(),
            "crop_scale": f"{crop.extent} m across {crop.size_px} px at the grasp centre's depth, jaw axis = +x",
            "gripper": gripper or {},
            "model": model,
            "counts": labels.counts(),
            "scenes": scenes,
            "files": files,
            "arrays": _ARRAYS,
        }
        _write_json(tmp / "manifest.json", manifest)
    return _recorded(store, FORMAT_CROPS, out, len(labels), files, started, labels)


def export_cornell(
    store: LabelStore,
    out: Path | str,
    rule: LabelRule | None = None,
    scene_id: str | None = None,
    negatives: bool = True,
) -> ExportResult:
    """Write each scene's labelled grasps as Cornell rectangles: ``cpos`` feasible, ``cneg`` infeasible.

    Needs only the database (candidate geometry), not the scene files.
    """
    started = time.perf_counter()
    out = Path(out)
    _check_out(out)
    labels = _labels(store, rule, scene_id)
    with atomic_folder(out) as tmp:
        files: list[dict[str, Any]] = []
        scenes: list[dict[str, Any]] = []
        for sid in labels.scenes():  # a loop over scenes
            record = store.scene(sid)
            rows, chosen = scene_labelled_candidates(store, labels, sid)
            vertices = rectangles_to_cornell(rectangles_from_candidates(chosen))
            feasible = labels.label[rows] == 1
            name = _safe_name(f"{record.path.stem}-{sid}")
            entry = _scene_entry(record, labels.subset(rows))
            entry.update({"width": record.width, "height": record.height, "camera": record.camera, "files": {}})
            kinds = [("cpos", feasible)] + ([("cneg", ~feasible)] if negatives else [])
            for kind, mask in kinds:  # positives and negatives
                path = tmp / f"{name}_{kind}.txt"  # the scene's hash apart from the suffix
                write_cornell(path, vertices[mask])
                ids = list(id_to_hex(chosen.ids[mask])) if mask.any() else []
                files.append({"path": path.name, "sha256": sha256_file(path), "count": int(mask.sum())})
                entry["files"][kind] = {"path": path.name, "count": int(mask.sum()), "candidates": ids}
            scenes.append(entry)
        manifest = {
            "format": FORMAT_CORNELL,
            "version": CORNELL_VERSION,
            **_provenance(store, labels, scene_id),
            "convention": (
                "4 lines 'x y' per rectangle, x = column, y = row (image pixels); vertex 0 -> 1 is the closing "
                "direction (length = opening width), 1 -> 2 the jaw (length = finger size); cpos = feasible, "
                "cneg = infeasible; candidates lists the ids in file order"
            ),
            "counts": labels.counts(),
            "scenes": scenes,
            "files": files,
        }
        _write_json(tmp / "manifest.json", manifest)
    count = int(labels.label.sum()) + (int((labels.label == 0).sum()) if negatives else 0)
    return _recorded(store, FORMAT_CORNELL, out, count, files, started, labels)


# --- helpers ------------------------------------------------------------------------------------

_ARRAYS = {
    "crops": "float16 (N, C, S, S) normalised height (channel 0) and, for crop.encoding height+validity, the valid "
    "share of depth (channel 1); metric scale, jaw axis = +x",
    "label": "uint8 (N,) 1 = feasible, 0 = infeasible",
    "candidate_id": "int64 (N,) stable candidate id",
    "candidate": "<U16 (N,) the id as 16 hex digits",
    "scene": "str (N,) scene id",
    "scene_hash": "<U64 (N,) sha256 of the scene's file",
    "part": "str (N,) scene file stem",
    "operator": "str (N,) operators whose current label this is, comma-separated",
    "labelled_at": "str (N,) UTC ISO time of the latest such label",
    "source": "str (N,) label sources, comma-separated",
    "center_uv": "float32 (N, 2) grasp centre, image pixels (u = column, v = row)",
    "center_m": "float32 (N, 3) grasp centre, camera frame, metres",
    "angle_rad": "float32 (N,) closing direction in the image, from +u towards +v",
    "width_m": "float32 (N,) contact width, metres",
    "crop_to_image": "float64 (N, 2, 3) affine: crop pixel (col, row) -> image pixel",
}


def _recorded(
    store: LabelStore,
    kind: str,
    out: Path,
    count: int,
    files: list[dict[str, Any]],
    started: float,
    labels: TrainingLabels,
) -> ExportResult:
    """Record the published export ``out`` in the database and describe it.

    When the database refuses the record (read-only, full disk) the published folder is removed
    again (it was absent or empty before the export), so a failed export leaves nothing.
    """
    try:
        record = store.record_export(kind, out / "manifest.json", count)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    return ExportResult(
        out, out / "manifest.json", count, files, record.id, record.sha256, time.perf_counter() - started,
        labels.counts(),
    )  # fmt: skip


def _labels(store: LabelStore, rule: LabelRule | None, scene_id: str | None) -> TrainingLabels:
    labels = training_labels(store, rule or LabelRule(), scene_id)
    if len(labels) == 0:
        where = f" of scene {scene_id}" if scene_id else ""
        raise ExportError(
            f"{store.path}: no labelled candidates in DB{where} (sources {', '.join(labels.rule.sources)}; "
            f"left out: {labels.left_out.get('disputed', 0)} disputed, {labels.left_out.get('skip_only', 0)} skipped only)"
            + "".join(
                f"; its {s} labels count with --source {s}"
                for s in store.event_sources()
                if s not in labels.rule.sources
            )
        )
    return labels


def _scene_entry(record: Any, labels: TrainingLabels) -> dict[str, Any]:
    return {
        "scene_id": record.scene_id,
        "path": str(record.path),
        "format": record.format,
        "capture": record.capture,
        "content_hash": record.content_hash,
        "part": record.path.stem,
        "count": len(labels),
        "feasible": int(labels.label.sum()),
    }


def _provenance(store: LabelStore, labels: TrainingLabels, scene_id: str | None) -> dict[str, Any]:
    from importlib import metadata

    try:
        version = metadata.version("binpick")
    except metadata.PackageNotFoundError:
        version = "unknown"
    db_path = str(store.path) if str(store.path) == ":memory:" else str(Path(store.path).resolve())
    return {
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "binpick": version,
        "command": " ".join(sys.argv),
        "database": db_path,
        "schema_version": store.schema_version,
        "scene_filter": scene_id,
        "label_rule": labels.rule.to_dict(),
    }


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.write_text(json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"{out}: already exists and is not an empty folder; choose a new --out")
    if not out.parent.exists():
        raise ExportError(f"{out.parent}: no such folder for the export")


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", text)
