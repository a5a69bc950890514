"""The labelled data a retrain, a report and an export read: which label events count, one label per
candidate, and the scenes and crops of the labelled candidates, read again from the database's files.

The label rule (:class:`LabelRule`), documented because training depends on it:

- Only the *current* label of each operator counts (undone events and superseded labels do not),
  and only events of the chosen sources (default: ``human`` and ``import``, i.e. people's
  judgements given in the app or imported from files; robot pick outcomes and synthetic ground
  truth only when asked for).
- ``skip`` is no opinion: a candidate only skipped is not used.
- A candidate whose operators disagree (one says feasible, another infeasible) is left out by
  default (``disagreements="exclude"``): a disputed grasp is not evidence either way, and the
  disagreement view of the app is where it gets resolved. ``"majority"`` keeps the label most
  operators gave and leaves out ties.

Scenes are read again from the paths the database records (``store.read.read_scene``) and
checked against their content hash; a moved file is found with ``binpick db relink``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from model.crops import CropConfig, Crops, extract_crops
from store.candidates import Candidates
from store.db import SOURCES, LabelStore, SceneRecord
from store.errors import ConfigError, SceneFormatError
from store.read import ReadOptions, read_scene
from store.scene import Scene

Disagreements = Literal["exclude", "majority"]

# --- which labels train -------------------------------------------------------------------------


@dataclass(frozen=True)
class LabelRule:
    """Which label events count and how disagreements between operators are resolved.

    sources: label event sources that count (``human``, ``robot``, ``import``, ``synthetic``);
        default: people's labels, given in the app (``human``) or imported (``import``).
    disagreements: ``"exclude"`` leaves out candidates with both feasible and infeasible current
        labels; ``"majority"`` keeps the label given by more operators (ties are left out).
    """

    sources: tuple[str, ...] = ("human", "import")
    disagreements: Disagreements = "exclude"

    def __post_init__(self) -> None:
        sources = tuple(self.sources)
        if not sources:
            raise ConfigError("label rule: sources must name at least one source")
        bad = [s for s in sources if s not in SOURCES]
        if bad:
            raise ConfigError(f"label rule: unknown source {bad[0]!r} (known: {', '.join(SOURCES)})")
        if self.disagreements not in ("exclude", "majority"):
            raise ConfigError(f"label rule: disagreements must be 'exclude' or 'majority', got {self.disagreements!r}")
        object.__setattr__(self, "sources", sources)

    def to_dict(self) -> dict[str, Any]:
        return {"sources": list(self.sources), "disagreements": self.disagreements}


@dataclass(frozen=True, eq=False)
class TrainingLabels:
    """One label per candidate, ordered by scene id then candidate id.

    ids: (N,) int64 candidate ids; label: (N,) uint8, 1 = feasible; scene_id: (N,) str;
    operators: (N,) str, the operators whose current label agrees with ``label``, comma-separated
    and sorted; labelled_at: (N,) str, UTC ISO time of the latest of those labels; sources: (N,)
    str, comma-separated sources of the operators' current labels.
    left_out: candidates with current labels that are not used: ``disputed`` (excluded by the
    rule), ``tied`` (majority rule, equal votes), ``skip_only``.
    """

    ids: np.ndarray
    label: np.ndarray
    scene_id: np.ndarray
    operators: np.ndarray
    labelled_at: np.ndarray
    sources: np.ndarray
    rule: LabelRule
    left_out: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, index: np.ndarray) -> TrainingLabels:
        return TrainingLabels(
            ids=self.ids[index],
            label=self.label[index],
            scene_id=self.scene_id[index],
            operators=self.operators[index],
            labelled_at=self.labelled_at[index],
            sources=self.sources[index],
            rule=self.rule,
            left_out=dict(self.left_out),
        )

    def scenes(self) -> list[str]:
        """The scene ids, sorted (the order of the rows)."""
        return sorted(set(self.scene_id.tolist()))

    def counts(self) -> dict[str, Any]:
        n_pos = int(self.label.sum())
        return {
            "labelled": len(self),
            "feasible": n_pos,
            "infeasible": len(self) - n_pos,
            "scenes": len(self.scenes()),
            "left_out": dict(self.left_out),
        }


def training_labels(store: LabelStore, rule: LabelRule | None = None, scene_id: str | None = None) -> TrainingLabels:
    """The current labels of ``store`` under ``rule`` (optionally of one scene), one per candidate.

    One query groups every operator's current label (the ``operator_labels`` view) per candidate
    (:meth:`store.db.LabelStore.label_votes`).
    """
    rule = rule or LabelRule()
    if scene_id is not None:
        store.scene(scene_id)  # NotFoundError naming the scene
    rows = store.label_votes(rule.sources, scene_id)
    if not rows:
        empty = np.zeros(0, dtype=str)
        return TrainingLabels(
            np.zeros(0, np.int64), np.zeros(0, np.uint8), empty, empty, empty, empty, rule,
            {"disputed": 0, "tied": 0, "skip_only": 0},
        )  # fmt: skip
    columns = list(zip(*rows, strict=True))
    ids = np.array(columns[0], dtype=np.int64)
    scene = np.array(columns[1], dtype=str)
    n_f = np.array(columns[2], dtype=np.int64)
    n_i = np.array(columns[3], dtype=np.int64)
    ops_f, ops_i, at_f, at_i, sources = (np.array(c, dtype=str) for c in columns[4:9])
    opinion = (n_f + n_i) > 0
    disputed = (n_f > 0) & (n_i > 0)
    if rule.disagreements == "exclude":
        keep = opinion & ~disputed
        tied = np.zeros_like(keep)
    else:
        tied = disputed & (n_f == n_i)
        keep = opinion & ~tied
    feasible = n_f > n_i
    left_out = {
        "disputed": int((disputed & ~keep).sum()),
        "tied": int(tied.sum()),
        "skip_only": int((~opinion).sum()),
    }
    return TrainingLabels(
        ids=ids[keep],
        label=feasible[keep].astype(np.uint8),
        scene_id=scene[keep],
        operators=np.where(feasible, ops_f, ops_i)[keep],
        labelled_at=np.where(feasible, at_f, at_i)[keep],
        sources=sources[keep],
        rule=rule,
        left_out=left_out,
    )


# --- scenes and crops from the database ---------------------------------------------------------


def read_db_scene(record: SceneRecord, db_path: Path | str) -> Scene:
    """Read the scene a database row points to and check it is the same content.

    Raises :class:`SceneFormatError` naming the file when it is missing (with the relink hint) or
    when its content no longer matches the recorded hash.
    """
    path = Path(record.path)
    if not path.exists():
        raise SceneFormatError(
            f"{path}: scene {record.scene_id} of {db_path} is missing; find moved files with "
            f"'binpick db relink DIR --db {db_path}'"
        )
    scene = read_scene(path, ReadOptions(capture=record.capture))
    if scene.scene_id != record.scene_id:
        raise SceneFormatError(
            f"{path}: content is scene {scene.scene_id}, but {db_path} recorded {record.scene_id} "
            "here (the file changed or was replaced)"
        )
    return scene


@dataclass(frozen=True, eq=False)
class LabelledScene:
    """The labelled candidates of one scene: the scene, the candidates (in ``labels`` order), labels."""

    record: SceneRecord
    scene: Scene
    candidates: Candidates
    labels: TrainingLabels


def labelled_scenes(
    store: LabelStore, labels: TrainingLabels, skipped: list[str] | None = None
) -> Iterator[LabelledScene]:
    """Each scene holding labelled candidates, read from disk, with those candidates (a loop over scenes).

    skipped: None: a missing or changed scene file raises :class:`SceneFormatError`; a list: the
    scene's id is appended to it and the scene is passed over.
    """
    for scene_id in labels.scenes():
        record = store.scene(scene_id)
        try:
            scene = read_db_scene(record, store.path)
        except SceneFormatError:
            if skipped is None:
                raise
            skipped.append(scene_id)
            continue
        rows, candidates = scene_labelled_candidates(store, labels, scene_id)
        yield LabelledScene(record, scene, candidates, labels.subset(rows))


def scene_labelled_candidates(
    store: LabelStore, labels: TrainingLabels, scene_id: str
) -> tuple[np.ndarray, Candidates]:
    """The rows of ``labels`` in scene ``scene_id`` and their candidates from the database, in that order."""
    rows = np.flatnonzero(labels.scene_id == scene_id)
    candidates = store.candidates_for_scene(scene_id)  # ordered by id
    return rows, candidates.subset(np.searchsorted(candidates.ids, labels.ids[rows]))


@dataclass(frozen=True, eq=False)
class LabelledCrops:
    """Crops of labelled candidates, rows in ``labels`` order.

    crops: (N, C, S, S) float16 (model.crops normalisation and channels); crop_to_image: (N, 2, 3) float64;
    candidates: per scene, the candidates the rows came from; records: the scenes' rows.
    """

    labels: TrainingLabels
    crops: np.ndarray
    crop_to_image: np.ndarray
    candidates: list[Candidates]
    records: list[SceneRecord]


def labelled_crops(
    store: LabelStore, labels: TrainingLabels, crop: CropConfig, log: Callable[[str], None] | None = None
) -> LabelledCrops:
    """Cut the crop of every labelled candidate, scene by scene, with ``crop``."""
    crops: list[np.ndarray] = []
    affines: list[np.ndarray] = []
    candidates: list[Candidates] = []
    records: list[SceneRecord] = []
    for item in labelled_scenes(store, labels):
        cut: Crops = extract_crops(item.scene, item.candidates, crop)
        crops.append(cut.images.astype(np.float16))
        affines.append(cut.crop_to_image)
        candidates.append(item.candidates)
        records.append(item.record)
        if log:
            log(f"{item.record.path.name}: {len(item.candidates)} labelled crops")
    s = crop.size_px
    return LabelledCrops(
        labels=labels,
        crops=np.concatenate(crops) if crops else np.zeros((0, crop.channels, s, s), np.float16),
        crop_to_image=np.concatenate(affines) if affines else np.zeros((0, 2, 3)),
        candidates=candidates,
        records=records,
    )
