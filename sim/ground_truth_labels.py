"""Label a database's candidates of synthetic scenes from their ground truth (``binpick db label-from-ground-truth``).

Each scene is read as the app reads it, its candidates are sampled with the sampler and gripper
the app uses (so the ids are the ones ``binpick serve`` shows), and every candidate is labelled
feasible / infeasible by :class:`sim.labels.SceneLabeller` against the meshes and poses of its
``<stem>.gt.json`` sidecar. The labels are written through :class:`annotator.labels.LabelBook`
(the one writer of labels) as source ``synthetic`` under the reserved operator name
``ground-truth``.

This module is where ``sim`` meets ``annotator``: it judges with ``sim``'s ground truth and writes
with ``annotator``'s label book (and strata by its failure report's causes). ``sim`` stands above
``annotator`` (``annotator`` never imports ``sim``), so both ``binpick db`` and the benchmarks
(``bench`` may not import ``cli``) use it.

Planted label errors (to try the report's confident learning, or a label-noise study): with
``flip_rate`` R each candidate of the chosen stratum has its label flipped with probability R.
The stratum (``flip_where``) is a ground-truth reason of :data:`sim.labels.REASONS` (``feasible``:
the truly feasible ones; ``collision``, ``width``, ...: the infeasible ones that failed that check),
a cause of the failure report (:data:`annotator.failure_modes.CAUSES`: ``missing_depth``,
``near_border``, ...), or ``any`` (every candidate). The draw is seeded per scene by the seed and
the scene id, so the same seed flips the same candidates whatever the order of the scenes.

Everything is computed before anything is written: a bad scene, a missing sidecar or a bad value
writes nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from annotator.failure_modes import CAUSES, grasp_causes
from annotator.labels import LabelBook
from model.gripper import Gripper
from sim.ground_truth import gt_path_for, read_ground_truth
from sim.labels import REASONS, LabelConfig, SceneLabeller
from store.candidates import Candidates, hash_str64, id_to_hex
from store.db import LabelStore
from store.errors import ConfigError
from store.scene import Scene

#: the operator name of ground-truth labels (reserved: only source ``synthetic`` writes under it)
OPERATOR = "ground-truth"
SOURCE = "synthetic"
#: every value ``flip_where`` takes
STRATA: tuple[str, ...] = ("any", *REASONS, *CAUSES)

Sampler = Callable[[Scene], Candidates]
Reader = Callable[[Path], Scene]


@dataclass(frozen=True)
class FlipConfig:
    """Planted label errors: flip each label of stratum ``where`` with probability ``rate``."""

    rate: float = 0.0
    where: str = "any"
    seed: int = 0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.rate) and 0.0 <= self.rate <= 1.0):
            raise ConfigError(f"--flip-rate: expected a probability in [0, 1], got {self.rate!r}")
        if self.where not in STRATA:
            raise ConfigError(f"--flip-where {self.where!r}: choose one of {', '.join(STRATA)}")


@dataclass
class SceneResult:
    """One scene's labels, computed but not yet written."""

    path: Path
    scene: Scene
    candidates: Candidates
    part: str
    feasible_gt: np.ndarray  # (N,) bool, the ground truth
    reason: np.ndarray  # (N,) int8 index into REASONS
    flipped: np.ndarray  # (N,) bool, planted errors
    stratum: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (N,) bool

    @property
    def labels(self) -> np.ndarray:
        """(N,) ``feasible`` / ``infeasible`` as written: the ground truth with the flips applied."""
        return np.where(self.feasible_gt ^ self.flipped, "feasible", "infeasible")

    def summary(self) -> dict[str, Any]:
        written = self.feasible_gt ^ self.flipped
        counts = np.bincount(self.reason.astype(np.int64), minlength=len(REASONS))
        return {
            "path": str(self.path),
            "scene_id": self.scene.scene_id,
            "part": self.part,
            "candidates": len(self.candidates),
            "feasible": int(written.sum()),
            "infeasible": int((~written).sum()),
            "ground_truth_feasible": int(self.feasible_gt.sum()),
            "reasons": {name: int(c) for name, c in zip(REASONS, counts, strict=True) if c},
            "in_stratum": int(self.stratum.sum()),
            "flipped": int(self.flipped.sum()),
            "flipped_ids": list(id_to_hex(self.candidates.ids[self.flipped])),
        }


def stratum_mask(where: str, reason: np.ndarray, cause_flags: dict[str, np.ndarray] | None) -> np.ndarray:
    """(N,) bool: the candidates of stratum ``where`` (see the module docstring)."""
    if where == "any":
        return np.ones(len(reason), bool)
    if where in REASONS:
        return np.asarray(reason) == REASONS.index(where)
    if cause_flags is None or where not in cause_flags:
        raise ConfigError(f"--flip-where {where!r}: no such stratum")
    return np.asarray(cause_flags[where], bool)


def plant_flips(stratum: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """(N,) bool: which candidates of ``stratum`` (N,) bool get their label flipped (each with
    probability ``rate``; one uniform draw per candidate, so a higher rate flips a superset)."""
    draw = rng.random(len(stratum))
    return np.asarray(stratum, bool) & (draw < rate)


def scene_rng(seed: int, scene_id: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, hash_str64(scene_id)]))


def label_scene(
    path: Path, reader: Reader, sampler: Sampler, gripper: Gripper, flips: FlipConfig, labels: LabelConfig
) -> SceneResult:
    """Read, sample and label one synthetic scene (nothing is written)."""
    if not gt_path_for(path).is_file():
        raise ConfigError(f"{path}: no ground-truth sidecar {gt_path_for(path).name} (not a synthetic scene)")
    scene = reader(path)
    gt = read_ground_truth(path)
    candidates = sampler(scene)
    judged = SceneLabeller(gt, gripper, labels).label(candidates)
    flags = None
    if flips.where in CAUSES:
        flags = grasp_causes(scene, candidates, gripper)[1]
    stratum = stratum_mask(flips.where, judged.reason, flags)
    flipped = plant_flips(stratum, flips.rate, scene_rng(flips.seed, scene.scene_id))
    return SceneResult(
        path=path,
        scene=scene,
        candidates=candidates,
        part=str(gt.part.get("name", "")),
        feasible_gt=np.asarray(judged.feasible, bool),
        reason=np.asarray(judged.reason),
        flipped=flipped,
        stratum=stratum,
    )


def write_labels(store: LabelStore, results: list[SceneResult]) -> int:
    """Register every scene and its candidates, and append their labels (through a
    :class:`LabelBook` of source ``synthetic``); returns the events written."""
    book = LabelBook(store, source=SOURCE)
    written = 0
    for r in results:  # a loop over scenes
        book.record_scene(r.scene, r.candidates)
        if len(r.candidates):
            written += book.label_many(r.candidates.ids, r.labels, OPERATOR)
    return written


def label_scenes(
    paths: list[Path],
    reader: Reader,
    sampler: Sampler,
    gripper: Gripper,
    flips: FlipConfig | None = None,
    labels: LabelConfig | None = None,
    log: Callable[[str], None] | None = None,
) -> list[SceneResult]:
    """Read, sample and label every synthetic scene of ``paths`` (nothing is written)."""
    flips = flips or FlipConfig()
    labels = labels or LabelConfig()
    if not paths:
        raise ConfigError("no synthetic scenes given")
    results = []
    for path in paths:  # a loop over scenes
        r = label_scene(path, reader, sampler, gripper, flips, labels)
        results.append(r)
        if log:
            log(f"{path}: {len(r.candidates)} candidates, {int(r.feasible_gt.sum())} feasible, "
                f"{int(r.flipped.sum())} flipped")  # fmt: skip
    return results


def label_from_ground_truth(store: LabelStore, results: list[SceneResult], flips: FlipConfig) -> dict[str, Any]:
    """Write the labels of :func:`label_scenes` into ``store``; returns the summary (``--json``)."""
    events = write_labels(store, results)
    scenes = [r.summary() for r in results]
    return {
        "database": str(store.path),
        "operator": OPERATOR,
        "source": SOURCE,
        "flip_rate": flips.rate,
        "flip_where": flips.where,
        "seed": flips.seed,
        "scenes": scenes,
        "candidates": sum(s["candidates"] for s in scenes),
        "feasible": sum(s["feasible"] for s in scenes),
        "infeasible": sum(s["infeasible"] for s in scenes),
        "flipped": sum(s["flipped"] for s in scenes),
        "label_events": events,
    }
