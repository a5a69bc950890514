"""Retrain the CNN's first stage (feature extractor + quality head) from the database's labels.

What a retrain does (:func:`retrain`)::

    labels  = training_labels(store, LabelRule())        # current labels, one per candidate
    crops   = labelled crops of every labelled scene, cut with the PARENT's crop configuration
    split   = train / validation BY SCENE (model.data.split_by_scene: a scene is wholly on one side)
    weights = model.train.train_stage(stage 1) from the parent's weights (or fresh ones: scratch);
              with ``nproc`` > 1, model.distributed's DistributedDataParallel loop (same split, seed)
    out/    = model.safetensors + model.json (metrics, the training record, parent), written to a
              temporary folder and renamed into place, then registered in ``models`` with its parent
    predictions of the new version for every candidate of every scene in the database

The labels (which events count, :class:`annotator.labelled_data.LabelRule`) and the crops are
:mod:`annotator.labelled_data`; the parent and registration :mod:`annotator.lineage`;
out-of-fold scores :mod:`annotator.cross_validation`.

The pose decoder (stage 2) is carried over unchanged from the parent: it was trained on the
parent's features, so after a retrain it is only approximately right until stage 2 is run again
(``binpick train --stage 2 --init OUT``); the checkpoint's JSON says so.

The split is stable: a scene's side depends only on its id, the seed and the validation share
(:func:`model.data.split_by_scene`), so a chain of retrains with the same ``--seed`` and
``--val-fraction`` keeps its validation scenes unseen; the checkpoint records every scene the
model or a retrained ancestor trained on, and the failure report never counts those as held out.

Progress: ``on_event`` is told ``{"kind": "phase", "phase": "crops" | "train" | "commit" |
"registered" | "score"}``, ``{"kind": "crops", "scene": name, "count": n}`` per scene and
``{"kind": "epoch", "epoch": k, "epochs": n, "train_loss": ..., "average_precision": ...}`` per
epoch (the app's Model tab, :mod:`annotator.retrain_job`).
"""

from __future__ import annotations

import re
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from annotator.labelled_data import LabelRule, TrainingLabels, labelled_crops, read_db_scene, training_labels
from annotator.lineage import ensure_registered
from annotator.retrain_recipe import retrain_recipe
from model.crops import CropConfig
from model.gripper import Gripper
from model.train_config import TrainConfig
from store.db import LabelStore, ModelRecord
from store.errors import BinpickError, ConfigError, SceneFormatError
from store.jsonio import json_safe
from store.scene import sha256_file
from store.write import atomic_folder

#: labelled scenes a retrain with validation needs: one held out, one to train on (model.data.split_by_scene)
MIN_SCENES = 2

Event = dict[str, Any]


class RetrainError(BinpickError):
    """Retraining cannot start or finish: no labels, one class only, a bad output folder."""


class RetrainCancelled(BaseException):
    """The retrain was cancelled (the app's Cancel); nothing was written. A BaseException, so that
    no ``except Exception`` on the way swallows it."""


# --- the configuration and the record -----------------------------------------------------------


@dataclass(frozen=True)
class RetrainConfig:
    """How a retrain runs.

    train: the stage-1 recipe (:func:`annotator.retrain_recipe.retrain_recipe`; its
        ``val_fraction`` and ``seed`` fix the split by scene, its ``threads`` the torch CPU
        threads per process).
    labels: which labels count (:class:`LabelRule`).
    scratch: train fresh weights instead of fine-tuning; then ``crop`` and ``gripper`` are
        required and ``widths`` picks the network's channels.
    score_all: after training, store the new model's scores of every candidate in the database.
    nproc: training processes (PyTorch DistributedDataParallel, gloo on CPU, NCCL on GPUs).
    """

    train: TrainConfig = field(default_factory=retrain_recipe)
    labels: LabelRule = field(default_factory=LabelRule)
    scratch: bool = False
    crop: CropConfig | None = None
    gripper: Gripper | None = None
    widths: tuple[int, int, int, int] | None = None
    score_all: bool = True
    progress: bool = False
    device: str | None = None
    nproc: int = 1

    def __post_init__(self) -> None:
        if self.train.stage != 1:
            raise ConfigError(f"retrain: trains stage 1, the recipe is of stage {self.train.stage}")
        if self.scratch and (self.crop is None or self.gripper is None):
            raise ConfigError("retrain from scratch needs a crop configuration and a gripper (--gripper FILE)")
        if self.nproc < 1:
            raise ConfigError(f"retrain: nproc must be >= 1, got {self.nproc}")

    @property
    def epochs(self) -> int:
        return self.train.epochs

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["labels"] = self.labels.to_dict()
        d["train"] = self.train.to_dict()
        d["crop"] = None if self.crop is None else self.crop.to_dict()
        d["gripper"] = None if self.gripper is None else self.gripper.to_dict()
        return d


@dataclass(frozen=True)
class RetrainRecord:
    """What a retrain records in the checkpoint's JSON (``training.retrain``) and where it came from.

    trained_on_scenes: every scene this model or a retrained ancestor trained on (never held out
    for it); validation_scenes_seen_by_ancestors: validation scenes among those.
    """

    database: str
    parent: str | None
    parent_version: str | None
    label_rule: dict[str, Any]
    labels: dict[str, Any]
    train_scenes: list[str]
    validation_scenes: list[str]
    trained_on_scenes: list[str]
    validation_scenes_seen_by_ancestors: list[str]
    config: dict[str, Any]
    recipe: dict[str, Any]
    epochs_done: int
    finished: bool
    seconds: float
    history: list[dict[str, Any]]
    pose_decoder: str
    processes: int = 1

    def to_dict(self) -> dict[str, Any]:
        return json_safe(asdict(self))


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
    processes: int = 1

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
                "processes": self.processes,
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
            }
        )


# --- retraining ---------------------------------------------------------------------------------


@dataclass
class _Start:
    """What training starts from: the network, its crop configuration and gripper, the parent's metadata."""

    net: Any
    crop: CropConfig
    gripper: dict[str, Any]
    meta: dict[str, Any]
    parent: Path | None


def _starting_point(parent: Path | str | None, config: RetrainConfig) -> _Start:
    from model.checkpoint import load_checkpoint
    from model.inference import checkpoint_crop
    from model.net import NetConfig, build_net

    if config.scratch:
        assert config.crop is not None and config.gripper is not None
        widths = config.widths or NetConfig().widths
        net_config = NetConfig(crop_size=config.crop.size_px, widths=widths, in_channels=config.crop.channels)
        net = build_net(net_config, seed=config.train.seed)
        meta = {"metrics": {}, "training": {}, "data": {}, "stages": []}
        return _Start(net, config.crop, config.gripper.to_dict(), meta, None)
    if parent is None:
        raise ConfigError("retrain: give a parent checkpoint to fine-tune, or train from scratch")
    loaded = load_checkpoint(Path(parent), expect_crop=config.crop)  # ConfigError names every differing field
    meta = {
        "metrics": loaded.metrics,
        "training": loaded.training,
        "data": loaded.data,
        "stages": loaded.stages,
        "approach": loaded.approach,
    }
    return _Start(loaded.net, checkpoint_crop(loaded), loaded.gripper, meta, Path(parent))


_EPOCH_LINE = re.compile(r"^stage 1 epoch (\d+): (.*)$")


def epoch_event(line: str, epochs: int) -> Event | None:
    """The per-epoch line of :func:`model.train.train_stage` (``stage 1 epoch K: key=value ...``)
    as an ``epoch`` event, or None for any other line."""
    match = _EPOCH_LINE.match(line)
    if match is None:
        return None
    event: Event = {"kind": "epoch", "epoch": int(match.group(1)), "epochs": epochs}
    for pair in match.group(2).split():
        key, _, value = pair.partition("=")
        try:
            event[key] = float(value)
        except ValueError:
            continue
    return event


def _train(net: Any, data: Any, config: RetrainConfig, log: Callable[[str], None]) -> Any:
    """Train ``net`` in place on ``data`` (one process, or ``config.nproc`` with DDP) -> StageResult."""
    from model.device import pick_device

    device = pick_device(config.device)
    if config.nproc > 1:
        from model.distributed import train_stage1_parallel

        return train_stage1_parallel(net, data, config.train, config.nproc, device=device, log=log)
    from model.distributed import in_worker, train_stage1_ddp

    if in_worker():  # launched by torchrun: this process is one rank of the group
        return train_stage1_ddp(net, data, config.train, device=device, log=log)
    from model.train import train_stage

    return train_stage(net, data, config.train, device=device, progress=config.progress, log=log)


def retrain(
    store: LabelStore,
    out: Path | str,
    parent: Path | str | None = None,
    config: RetrainConfig | None = None,
    log: Callable[[str], None] | None = None,
    on_event: Callable[[Event], None] | None = None,
) -> RetrainResult:
    """Retrain stage 1 from ``store``'s labels and write the new checkpoint folder ``out``.

    parent: checkpoint folder to fine-tune (None with ``config.scratch``: fresh weights).
    ``out`` must not exist yet (or be an empty folder). Raises :class:`RetrainError` when there
    are no usable labels, labels of one class only, or no training scene after the split;
    :class:`ConfigError` when the parent's crop configuration differs from ``config.crop``.
    Under torchrun (several ranks) only rank 0 writes, registers and scores.
    """
    from model.data import CropSet, split_by_scene
    from model.distributed import is_writer

    config = config or RetrainConfig()
    recipe = config.train
    emit = on_event or (lambda _event: None)
    out = Path(out)
    _check_out(out)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    start = _starting_point(parent, config)
    labels = training_labels(store, config.labels)
    check_trainable(labels, recipe.val_fraction, recipe.seed, store.path)
    parent_version = ensure_registered(store, start.parent) if start.parent is not None and is_writer() else None

    def say(line: str) -> None:
        if log:
            log(line)
        if line.endswith(" labelled crops"):
            name, _, rest = line.partition(": ")
            emit({"kind": "crops", "scene": name, "count": int(rest.split()[0])})
        event = epoch_event(line, recipe.epochs)
        if event is not None:
            emit(event)

    emit({"kind": "phase", "phase": "crops"})
    cut = labelled_crops(store, labels, start.crop, say)
    seconds["crops"] = time.perf_counter() - t0
    data = CropSet(
        crops=cut.crops,
        scene=labels.scene_id,
        part=np.full(len(labels), "labelled", dtype="<U8"),
        label=labels.label,
    )
    train_idx, val_idx = split_by_scene(labels.scene_id, recipe.val_fraction, recipe.seed)
    if len(train_idx) == 0 or len(np.unique(labels.label[train_idx])) < 2:
        raise RetrainError(
            f"{store.path}: the training scenes (after holding out {len(np.unique(labels.scene_id[val_idx]))} "
            "validation scene(s)) hold labels of one class only; label more scenes or lower --val-fraction"
        )
    emit({"kind": "phase", "phase": "train"})
    t1 = time.perf_counter()
    result = _train(start.net, data, config, say)
    start.net.cpu().eval()
    seconds["train"] = time.perf_counter() - t1
    if not is_writer():  # another rank of a torchrun group: rank 0 writes the one checkpoint
        raise SystemExit(0)

    record = _record(store, labels, train_idx, val_idx, start, parent_version, config, result)
    checkpoint = _checkpoint(start, config, labels, record, result)
    emit({"kind": "phase", "phase": "commit"})
    with atomic_folder(out) as tmp:  # out is absent or empty (checked above)
        from model.checkpoint import save_checkpoint

        save_checkpoint(checkpoint, tmp)
    try:
        version = _register(store, out, checkpoint, parent_version, record)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)  # nothing half-done: no unregistered checkpoint left
        raise
    emit({"kind": "phase", "phase": "registered", "version": version})
    if log:
        log(f"registered {version} (parent {parent_version or 'none'}) in {store.path}")

    t2 = time.perf_counter()
    predictions, skipped = (0, [])
    if config.score_all:
        emit({"kind": "phase", "phase": "score"})
        predictions, skipped = score_database(store, out, version, log)
    seconds["score"] = time.perf_counter() - t2
    seconds["total"] = time.perf_counter() - t0
    if record.validation_scenes_seen_by_ancestors and log:
        log(
            f"{len(record.validation_scenes_seen_by_ancestors)} validation scene(s) were training scenes of an "
            "ancestor model; its held-out metrics flatter it there (keep --seed and --val-fraction across retrains)"
        )
    return RetrainResult(
        version=version,
        parent_version=parent_version,
        checkpoint=out,
        labels=labels.counts(),
        split={
            "by": "scene",
            "train_scenes": len(record.train_scenes),
            "validation_scenes": len(record.validation_scenes),
            "train": result.split["train"],
            "validation": result.split["validation"],
        },
        metrics=json_safe(result.metrics),
        history=result.history,
        predictions=predictions,
        seconds=seconds,
        skipped_scenes=skipped,
        processes=record.processes,
    )


def _record(
    store: LabelStore,
    labels: TrainingLabels,
    train_idx: np.ndarray,
    val_idx: np.ndarray,
    start: _Start,
    parent_version: str | None,
    config: RetrainConfig,
    result: Any,
) -> RetrainRecord:
    from model.distributed import world_size

    val_scenes = sorted(set(labels.scene_id[val_idx].tolist()))
    train_scenes = sorted(set(labels.scene_id[train_idx].tolist()))
    # scenes this model or any retrained ancestor learned from: never held out for it
    parent_retrain = start.meta["training"].get("retrain") or {}
    trained_on = sorted(set(parent_retrain.get("trained_on_scenes", [])) | set(train_scenes))
    stage2 = not config.scratch and 2 in start.meta["stages"]
    return RetrainRecord(
        database=str(Path(store.path).resolve()) if str(store.path) != ":memory:" else ":memory:",
        parent=None if start.parent is None else str(start.parent.resolve()),
        parent_version=parent_version,
        label_rule=config.labels.to_dict(),
        labels=labels.counts(),
        train_scenes=train_scenes,
        validation_scenes=val_scenes,
        trained_on_scenes=trained_on,
        validation_scenes_seen_by_ancestors=sorted(set(val_scenes) & set(trained_on)),
        config=config.to_dict(),
        recipe=config.train.to_dict(),
        epochs_done=result.epochs_done,
        finished=result.finished,
        seconds=round(result.seconds, 2),
        history=result.history,
        pose_decoder=_pose_decoder_note(stage2, start.net.config.pose_features, parent_version),
        processes=max(config.nproc, world_size()),
    )


def _pose_decoder_note(carried_over: bool, pose_features: str, parent_version: str | None) -> str:
    """What the record says of the pose decoder a retrain keeps (stage 1 changed under it)."""
    if not carried_over:
        return "fresh (untrained)"
    if pose_features == "own":
        return f"carried over from {parent_version} with its own extractor (unchanged by this retrain)"
    return (
        f"carried over from {parent_version}; the extractor changed since, run 'binpick train --stage 2 "
        "--init THIS' to refresh it"
    )


def _checkpoint(
    start: _Start, config: RetrainConfig, labels: TrainingLabels, record: RetrainRecord, result: Any
) -> Any:
    from model.checkpoint import LEGACY_APPROACH, Checkpoint

    meta = start.meta
    metrics = {k: v for k, v in meta["metrics"].items() if k != "stage1"}
    if "stage2" in metrics:
        metrics["stage2_of_parent"] = metrics.pop("stage2")
    metrics["stage1"] = {**result.metrics, "split": result.split}
    info = record.to_dict()
    return Checkpoint(
        net=start.net,
        crop=start.crop.to_dict(),
        gripper=start.gripper,
        approach=dict(meta.get("approach") or LEGACY_APPROACH),  # the decoder is the parent's
        stages=[1] if config.scratch else sorted({1, *meta["stages"]}),
        data={**meta["data"], "stage1": {"database": record.database, **labels.counts()}},
        training={**meta["training"], "stage1": info, "retrain": info},
        metrics=json_safe(metrics),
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


def _register(store: LabelStore, out: Path, checkpoint: Any, parent_version: str | None, record: RetrainRecord) -> str:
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
                    "label_rule": record.label_rule,
                    "recipe": record.recipe,
                }
            ),
            metrics=json_safe({"stage1": meta["metrics"]["stage1"], "labels": record.labels}),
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


def check_trainable(labels: TrainingLabels, val_fraction: float, seed: int, db_path: Path | str) -> None:
    """Refuse labels a retrain cannot learn from (none, one class only) and a split that would hold
    out no validation scene (a model registered with "AP n/a"): :class:`RetrainError`, one line."""
    from model.data import split_by_scene

    _check_labels(labels, db_path)
    if val_fraction > 0 and len(split_by_scene(labels.scene_id, val_fraction, seed)[1]) == 0:
        raise RetrainError(
            f"{db_path}: {len(labels.scenes())} labelled scene(s); holding out a validation scene needs at least "
            f"{MIN_SCENES} labelled scenes (label candidates of another scene, or train without validation: "
            "--val-fraction 0)"
        )


def stderr_log(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
