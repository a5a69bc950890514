"""Retrain the CNN's first stage (feature extractor + quality head) from the database's labels.

What a retrain does (:func:`retrain`)::

    labels  = training_labels(store, LabelRule())        # current labels, one per candidate
    crops   = labelled crops of every labelled scene, cut with the PARENT's crop configuration
    split   = train / validation BY SCENE (model.data.split_by_scene: a scene is wholly on one side)
    weights = model.train.train_stage(stage 1) from the parent's weights (or fresh ones: scratch)
    out/    = model.safetensors + model.json (metrics, label rule, split, parent), written to a
              temporary folder and renamed into place, then registered in ``models`` with its parent
    predictions of the new version for every candidate of every scene in the database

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

The pose decoder (stage 2) is carried over unchanged from the parent: it was trained on the
parent's features, so after a retrain it is only approximately right until stage 2 is run again
(``binpick train --stage 2 --init OUT``); the checkpoint's JSON says so.

The split is stable: a scene's side depends only on its id, the seed and the validation share
(:func:`model.data.split_by_scene`), so a chain of retrains with the same ``--seed`` and
``--val-fraction`` keeps its validation scenes unseen; the checkpoint records every scene the
model or a retrained ancestor trained on, and the failure report never counts those as held out.

Scenes are read again from the paths the database records (``store.read.read_scene``) and
checked against their content hash; a moved file is found with ``binpick db relink``.
"""

from __future__ import annotations

import copy
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from model.crops import CropConfig, Crops, extract_crops
from model.gripper import Gripper
from store.candidates import Candidates
from store.db import SOURCES, LabelStore, ModelRecord, SceneRecord
from store.errors import BinpickError, ConfigError, SceneFormatError
from store.jsonio import json_safe
from store.read import ReadOptions, read_scene
from store.scene import Scene, sha256_file
from store.write import atomic_folder

Disagreements = Literal["exclude", "majority"]
#: labelled scenes a retrain with validation needs: one held out, one to train on (model.data.split_by_scene)
MIN_SCENES = 2


class RetrainError(BinpickError):
    """Retraining cannot start or finish: no labels, one class only, a bad output folder."""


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

    One query groups every operator's current label (the ``operator_labels`` view) per candidate.
    """
    rule = rule or LabelRule()
    if scene_id is not None:
        store.scene(scene_id)  # NotFoundError naming the scene
    marks = ", ".join("?" * len(rule.sources))
    scene_filter = " AND c.scene_id = ?" if scene_id is not None else ""
    params: list[Any] = [*rule.sources, *([scene_id] if scene_id is not None else [])]
    # ordered subquery: group_concat then lists operators in name order (SQLite 3.40 has no
    # ORDER BY inside group_concat)
    sql = (
        "SELECT candidate_id, scene_id, sum(label = 'feasible'), sum(label = 'infeasible'),"
        " coalesce(group_concat(CASE WHEN label = 'feasible' THEN operator END, ','), ''),"
        " coalesce(group_concat(CASE WHEN label = 'infeasible' THEN operator END, ','), ''),"
        " coalesce(max(CASE WHEN label = 'feasible' THEN created_at END), ''),"
        " coalesce(max(CASE WHEN label = 'infeasible' THEN created_at END), ''),"
        " group_concat(DISTINCT source)"
        " FROM (SELECT o.candidate_id, c.scene_id, o.operator, o.label, o.created_at, o.source"
        "       FROM operator_labels o JOIN candidates c ON c.id = o.candidate_id"
        f"      WHERE o.source IN ({marks}){scene_filter} ORDER BY o.candidate_id, o.operator)"
        " GROUP BY candidate_id ORDER BY scene_id, candidate_id"
    )
    rows = store.db.execute(sql, params).fetchall()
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


# --- the parent model ---------------------------------------------------------------------------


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


# --- retraining ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class RetrainConfig:
    """How a retrain runs.

    epochs, batch_size: of the stage-1 training (default recipe of :mod:`model.train` otherwise).
    lr: learning rate; None: 5e-4 when fine-tuning a parent (small steps keep what it knew),
        2e-3 (the default recipe's) from scratch.
    negatives_per_positive: None (default): every labelled crop every epoch (operators' labels
        are far less unbalanced than synthetic ones); a number subsamples infeasible crops as
        :class:`model.train.TrainConfig` does.
    val_fraction: share of scenes held out; seed: split, shuffling, augmentation, fresh weights.
    labels: which labels count (:class:`LabelRule`).
    scratch: train fresh weights instead of fine-tuning; then ``crop`` and ``gripper`` are
        required and ``widths`` picks the network's channels.
    score_all: after training, store the new model's scores of every candidate in the database.
    """

    epochs: int = 10
    batch_size: int = 64
    lr: float | None = None
    negatives_per_positive: float | None = None
    val_fraction: float = 0.2
    seed: int = 0
    max_minutes: float | None = None
    threads: int | None = None
    device: str | None = None
    labels: LabelRule = field(default_factory=LabelRule)
    scratch: bool = False
    crop: CropConfig | None = None
    gripper: Gripper | None = None
    widths: tuple[int, int, int, int] | None = None
    score_all: bool = True
    progress: bool = False

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ConfigError(f"retrain: epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ConfigError(f"retrain: batch_size must be >= 1, got {self.batch_size}")
        if self.lr is not None and not self.lr > 0:
            raise ConfigError(f"retrain: lr must be > 0, got {self.lr}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"retrain: val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.scratch and (self.crop is None or self.gripper is None):
            raise ConfigError("retrain from scratch needs a crop configuration and a gripper (--gripper FILE)")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["labels"] = self.labels.to_dict()
        d["crop"] = None if self.crop is None else self.crop.to_dict()
        d["gripper"] = None if self.gripper is None else self.gripper.to_dict()
        return d


@dataclass
class RetrainResult:
    """What a retrain produced (``to_dict`` is the ``--json`` output of ``binpick retrain``)."""

    version: str
    parent_version: str | None
    checkpoint: Path
    labels: dict[str, Any]
    split: dict[str, Any]
    metrics: dict[str, Any]
    history: list[dict[str, Any]]
    predictions: int
    seconds: dict[str, float]
    skipped_scenes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return json_safe(
            {
                "version": self.version,
                "parent_version": self.parent_version,
                "checkpoint": str(self.checkpoint),
                "labels": self.labels,
                "split": self.split,
                "metrics": self.metrics,
                "epochs": len(self.history),
                "history": self.history,
                "predictions": self.predictions,
                "skipped_scenes": self.skipped_scenes,
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
            }
        )


def retrain(
    store: LabelStore,
    out: Path | str,
    parent: Path | str | None = None,
    config: RetrainConfig | None = None,
    log: Callable[[str], None] | None = None,
) -> RetrainResult:
    """Retrain stage 1 from ``store``'s labels and write the new checkpoint folder ``out``.

    parent: checkpoint folder to fine-tune (None with ``config.scratch``: fresh weights).
    ``out`` must not exist yet (or be an empty folder). Raises :class:`RetrainError` when there
    are no usable labels, labels of one class only, or no training scene after the split;
    :class:`ConfigError` when the parent's crop configuration differs from ``config.crop``.
    """
    from model.checkpoint import LEGACY_APPROACH, Checkpoint, load_checkpoint, save_checkpoint
    from model.data import CropSet, split_by_scene
    from model.inference import checkpoint_crop
    from model.net import NetConfig, build_net, pick_device
    from model.train import named_config, train_stage

    config = config or RetrainConfig()
    say = log or (lambda _line: None)
    out = Path(out)
    _check_out(out)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()

    parent_meta: dict[str, Any] = {"metrics": {}, "training": {}, "data": {}, "stages": []}
    parent_version: str | None = None
    if config.scratch:
        assert config.crop is not None and config.gripper is not None
        crop, gripper = config.crop, config.gripper.to_dict()
        widths = config.widths or NetConfig().widths
        net = build_net(NetConfig(crop_size=crop.size_px, widths=widths, in_channels=crop.channels), seed=config.seed)
    else:
        if parent is None:
            raise ConfigError("retrain: give a parent checkpoint to fine-tune, or train from scratch")
        parent = Path(parent)
        loaded = load_checkpoint(parent, expect_crop=config.crop)  # ConfigError names every differing field
        crop = checkpoint_crop(loaded)
        gripper, net = loaded.gripper, loaded.net
        parent_meta = {
            "metrics": loaded.metrics,
            "training": loaded.training,
            "data": loaded.data,
            "stages": loaded.stages,
            "approach": loaded.approach,
        }

    labels = training_labels(store, config.labels)
    _check_labels(labels, store.path)
    _check_scenes(labels, config.val_fraction, config.seed, store.path)
    if parent is not None and not config.scratch:
        parent_version = ensure_registered(store, Path(parent))
    cut = labelled_crops(store, labels, crop, say)
    seconds["crops"] = time.perf_counter() - t0
    data = CropSet(
        crops=cut.crops,
        scene=labels.scene_id,
        part=np.full(len(labels), "labelled", dtype="<U8"),
        label=labels.label,
    )
    recipe = named_config(
        "default",
        1,
        epochs=config.epochs,
        batch_size=config.batch_size,
        lr=config.lr or (2e-3 if config.scratch else 5e-4),
        val_fraction=config.val_fraction,
        seed=config.seed,
        max_minutes=config.max_minutes,
        threads=config.threads,
    )
    recipe = replace(recipe, name="retrain", negatives_per_positive=config.negatives_per_positive)
    train_idx, val_idx = split_by_scene(labels.scene_id, recipe.val_fraction, recipe.seed)
    if len(train_idx) == 0 or len(np.unique(labels.label[train_idx])) < 2:
        raise RetrainError(
            f"{store.path}: the training scenes (after holding out {len(np.unique(labels.scene_id[val_idx]))} "
            "validation scene(s)) hold labels of one class only; label more scenes or lower --val-fraction"
        )
    t1 = time.perf_counter()
    device = pick_device(config.device)
    result = train_stage(net, data, recipe, device=device, progress=config.progress, log=log)
    net.cpu().eval()
    seconds["train"] = time.perf_counter() - t1

    val_scenes = sorted(set(labels.scene_id[val_idx].tolist()))
    train_scenes = sorted(set(labels.scene_id[train_idx].tolist()))
    # scenes this model or any retrained ancestor learned from: never held out for it
    parent_retrain = parent_meta["training"].get("retrain") or {}
    trained_on = sorted(set(parent_retrain.get("trained_on_scenes", [])) | set(train_scenes))
    seen_by_ancestors = sorted(set(val_scenes) & set(trained_on))
    retrain_info = {
        "database": str(Path(store.path).resolve()) if str(store.path) != ":memory:" else ":memory:",
        "parent": None if parent is None or config.scratch else str(Path(parent).resolve()),
        "parent_version": parent_version,
        "label_rule": config.labels.to_dict(),
        "labels": labels.counts(),
        "train_scenes": train_scenes,
        "validation_scenes": val_scenes,
        "trained_on_scenes": trained_on,
        "validation_scenes_seen_by_ancestors": seen_by_ancestors,
        "config": config.to_dict(),
        "recipe": recipe.to_dict(),
        "epochs_done": result.epochs_done,
        "finished": result.finished,
        "seconds": round(result.seconds, 2),
        "history": result.history,
        "pose_decoder": (
            "fresh (untrained)"
            if config.scratch or 2 not in parent_meta["stages"]
            else f"carried over from {parent_version}; the extractor changed since, run 'binpick train --stage 2 "
            "--init THIS' to refresh it"
        ),
    }
    metrics = {k: v for k, v in parent_meta["metrics"].items() if k != "stage1"}
    if "stage2" in metrics:
        metrics["stage2_of_parent"] = metrics.pop("stage2")
    metrics["stage1"] = {**result.metrics, "split": result.split}
    stages = [1] if config.scratch else sorted({1, *parent_meta["stages"]})
    checkpoint = Checkpoint(
        net=net,
        crop=crop.to_dict(),
        gripper=gripper,
        approach=dict(parent_meta.get("approach") or LEGACY_APPROACH),  # the decoder is the parent's
        stages=stages,
        data={**parent_meta["data"], "stage1": {"database": retrain_info["database"], **labels.counts()}},
        training={**parent_meta["training"], "stage1": retrain_info, "retrain": retrain_info},
        metrics=json_safe(metrics),
    )
    with atomic_folder(out) as tmp:  # out is absent or empty (checked above)
        save_checkpoint(checkpoint, tmp)
    try:
        version = _register(store, out, checkpoint, parent_version, retrain_info)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)  # nothing half-done: no unregistered checkpoint left
        raise
    say(f"registered {version} (parent {parent_version or 'none'}) in {store.path}")

    t2 = time.perf_counter()
    predictions, skipped = (0, [])
    if config.score_all:
        predictions, skipped = score_database(store, out, version, say)
    seconds["score"] = time.perf_counter() - t2
    seconds["total"] = time.perf_counter() - t0
    if seen_by_ancestors:
        say(
            f"{len(seen_by_ancestors)} validation scene(s) were training scenes of an ancestor model; "
            "its held-out metrics flatter it there (keep --seed and --val-fraction across retrains)"
        )
    return RetrainResult(
        version=version,
        parent_version=parent_version,
        checkpoint=out,
        labels=labels.counts(),
        split={
            "by": "scene",
            "train_scenes": len(train_scenes),
            "validation_scenes": len(val_scenes),
            "train": result.split["train"],
            "validation": result.split["validation"],
        },
        metrics=json_safe(result.metrics),
        history=result.history,
        predictions=predictions,
        seconds=seconds,
        skipped_scenes=skipped,
    )


def score_database(
    store: LabelStore, folder: Path, version: str, log: Callable[[str], None] | None = None
) -> tuple[int, list[str]]:
    """Score every candidate of every scene with the checkpoint ``folder``; store as ``version``.

    Scenes whose files are missing are skipped and returned (their ids) rather than failing the
    whole pass: the model is already registered, and ``binpick db relink`` can bring them back.
    """
    from model.inference import load_model, score_candidates

    model = load_model(folder)
    total, skipped = 0, []
    for record in store.scenes():  # a loop over scenes
        candidates = store.candidates_for_scene(record.scene_id)
        if len(candidates) == 0:
            continue
        try:
            scene = read_db_scene(record, store.path)
        except SceneFormatError as error:
            skipped.append(record.scene_id)
            if log:
                log(f"not scored: {error}")
            continue
        scores, _ = score_candidates(model, scene, candidates)
        total += store.add_predictions(version, candidates.ids, np.clip(scores, 0.0, 1.0))
    return total, skipped


def _register(store: LabelStore, out: Path, checkpoint: Any, parent_version: str | None, info: dict[str, Any]) -> str:
    from model.checkpoint import model_version

    version = model_version(out)
    meta = checkpoint.meta()
    store.add_model(
        ModelRecord(
            version=version,
            checkpoint_path=str(out.resolve()),
            sha256=sha256_file(out / "model.safetensors"),
            config=json_safe(
                {
                    "net": meta["net"],
                    "crop": meta["crop"],
                    "gripper": meta["gripper"],
                    "stages": meta["stages"],
                    "label_rule": info["label_rule"],
                    "recipe": info["recipe"],
                }
            ),
            metrics=json_safe({"stage1": meta["metrics"]["stage1"], "labels": info["labels"]}),
            parent_version=parent_version,
        )
    )
    return version


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RetrainError(f"{out}: already exists and is not an empty folder; choose a new --out")
    for folder in out.parents:  # missing parent folders are created when the checkpoint is written
        if folder.exists():
            if not folder.is_dir():
                raise RetrainError(f"{folder}: not a folder; choose another --out")
            break


def _check_labels(labels: TrainingLabels, db_path: Path | str) -> None:
    if len(labels) == 0:
        left = labels.left_out
        raise RetrainError(
            f"{db_path}: no labelled candidates in DB (sources {', '.join(labels.rule.sources)}; left out: "
            f"{left.get('disputed', 0)} disputed, {left.get('skip_only', 0)} skipped only)"
        )
    n_pos = int(labels.label.sum())
    if n_pos == 0 or n_pos == len(labels):
        raise RetrainError(
            f"{db_path}: labels of one class only ({n_pos} feasible, {len(labels) - n_pos} infeasible); "
            "label some of each before retraining"
        )


def _check_scenes(labels: TrainingLabels, val_fraction: float, seed: int, db_path: Path | str) -> None:
    """Refuse a split that would hold out no validation scene (a model registered with "AP n/a")."""
    from model.data import split_by_scene

    if val_fraction > 0 and len(split_by_scene(labels.scene_id, val_fraction, seed)[1]) == 0:
        raise RetrainError(
            f"{db_path}: {len(labels.scenes())} labelled scene(s); holding out a validation scene needs at least "
            f"{MIN_SCENES} labelled scenes (label candidates of another scene, or train without validation: "
            "--val-fraction 0)"
        )


def stderr_log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


# --- out-of-fold scores (cross-validation by scene) ---------------------------------------------


def scene_folds(scene_id: np.ndarray, folds: int, seed: int = 0) -> np.ndarray:
    """(N,) fold index in [0, k) per row, whole scenes per fold (k = min(folds, number of scenes)).

    Scenes are dealt round-robin in the order of a seeded hash of their ids, so fold sizes differ
    by at most one scene.
    """
    from store.candidates import hash_str64

    if folds < 2:
        raise ConfigError(f"folds must be >= 2, got {folds}")
    names, inverse = np.unique(scene_id, return_inverse=True)
    if len(names) < 2:
        raise RetrainError(f"cross-validation by scene needs at least 2 labelled scenes, got {len(names)}")
    key = np.array([hash_str64(f"{seed}:{s}") for s in names.tolist()], dtype=np.int64)  # a loop over scenes
    rank = np.empty(len(names), np.int64)
    rank[np.argsort(key, kind="stable")] = np.arange(len(names))
    return (rank % min(folds, len(names)))[inverse]


def out_of_fold_scores(
    parent: Path | str,
    crops: np.ndarray,
    labels: np.ndarray,
    scene_id: np.ndarray,
    folds: int = 5,
    epochs: int = 3,
    batch_size: int = 64,
    lr: float = 5e-4,
    seed: int = 0,
    threads: int | None = None,
    device: str | None = None,
    log: Callable[[str], None] | None = None,
) -> np.ndarray:
    """Scores of every row from a fine-tune of ``parent`` that never saw the row's scene.

    crops: (N, C, S, S) cut with the parent's crop configuration; labels: (N,) 0/1;
    scene_id: (N,). For each of the k folds (whole scenes, :func:`scene_folds`) the parent is
    fine-tuned on the other folds and scores this one: what confident learning needs to find
    label errors among all labels, not only a held-out split. NaN where a fold's training part
    held one class only (nothing to learn from). Returns (N,) float64.
    """
    from model.checkpoint import load_checkpoint
    from model.data import CropSet
    from model.net import pick_device
    from model.train import named_config, predict_batched, train_stage

    fold = scene_folds(scene_id, folds, seed)
    parent_net = load_checkpoint(parent).net  # read once; each fold fine-tunes a copy
    k = int(fold.max()) + 1
    dev = pick_device(device)
    recipe = named_config("default", 1, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, threads=threads)
    recipe = replace(recipe, name="out-of-fold", val_fraction=0.0, negatives_per_positive=None)
    scores = np.full(len(labels), np.nan)
    for f in range(k):  # a loop over folds
        held, train = fold == f, fold != f
        if len(np.unique(labels[train])) < 2:
            continue
        net = copy.deepcopy(parent_net)
        data = CropSet(
            crops=crops[train],
            scene=scene_id[train],
            part=np.full(int(train.sum()), "labelled", dtype="<U8"),
            label=labels[train].astype(np.uint8),
        )
        train_stage(net, data, recipe, device=dev, progress=False)
        scores[held] = predict_batched(net, crops[held], 1, dev)
        if log:
            log(f"fold {f + 1}/{k}: {int(train.sum())} training crops, {int(held.sum())} scored")
    return scores
