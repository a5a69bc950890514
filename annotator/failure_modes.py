"""Failure modes of a model on labelled candidates: which kinds of grasps it still gets wrong.

:func:`failure_report` scores the held-out labelled candidates with a model and returns

- the confusion matrix at a threshold and the stage-1 metrics (AP, ROC-AUC, accuracy, ECE);
- false positives (scored feasible, labelled infeasible) and false negatives grouped by causes
  computed from the scene and the grasp (:func:`grasp_causes`), each with counts, rates and
  the candidate ids (16 hex digits) so the app can jump to them;
- likely label errors by confident learning (Cleanlab's idea): a candidate labelled infeasible
  whose score is at least the mean score of the candidates labelled feasible (or the reverse)
  is one the model contradicts confidently; sorted by how confidently.

"Held out" is the validation scenes a ``binpick retrain`` recorded in the model's JSON; for a
model trained elsewhere (the labels in this database were never its training data) every
labelled candidate counts. Predictions on training scenes flatter a model, so they are left out
unless asked for (``scope="all"``).

The causes (thresholds in :class:`CauseThresholds`; geometry in the gripper's terms, the
approach taken as straight down the view axis, as the 4-DoF grasp does):

- ``missing_depth``: share of the jaw region (both open fingers and what lies between them,
  ``finger_width_m`` across) without measured depth.
- ``near_border``: distance from the open fingers' footprint to the border of the sampler's
  region of interest (the bin's inside, when the candidates were sampled with one) or of the
  image.
- ``touching_neighbours``: clearance around the open fingers: the smallest distance in the image
  plane from a finger's footprint to a surface the fingers must pass to reach the contacts:
  nearer the camera than the grasp centre's depth + ``insertion_m`` (how far the finger pads
  must reach past the contacts, default 5 mm; at most ``finger_depth_m``); 0 when such a
  surface is inside a finger's footprint.
- ``tilted_surface``: angle between the surface normal at the grasp centre (from the point map)
  and the viewing ray.
- ``width_near_limit``: the contact width lies within a margin of the gripper's smallest or
  largest opening.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from annotator.labelled_data import LabelRule, TrainingLabels, labelled_scenes, training_labels
from annotator.physics import CLEARANCE_SEARCH_M, PRE_GRASP_MARGIN_M
from model.crops import extract_crops
from model.gripper import Gripper
from model.metrics import quality_metrics
from store.camera import TelecentricCamera
from store.candidates import Candidates, id_to_hex
from store.db import LabelStore
from store.errors import BinpickError, ConfigError
from store.jsonio import json_safe
from store.scene import Scene

CAUSES: tuple[str, ...] = (
    "missing_depth",
    "near_border",
    "touching_neighbours",
    "tilted_surface",
    "width_near_limit",
)
Scope = Literal["held_out", "all"]


class ReportError(BinpickError):
    """A failure-mode report cannot be made: no labelled candidates in scope, unusable model."""


@dataclass(frozen=True)
class CauseThresholds:
    """When a grasp counts as having each cause (metres, degrees, fractions).

    insertion_m: how far past the contacts the finger pads must reach (for the clearance).
    """

    missing_depth_fraction: float = 0.10
    border_distance_m: float = 0.010
    clearance_m: float = 0.004
    tilt_deg: float = 30.0
    width_margin_m: float = 0.004
    insertion_m: float = 0.005

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ConfigError(f"failure-mode thresholds: {key} must be a number >= 0, got {value!r}")
        if self.missing_depth_fraction > 1:
            raise ConfigError("failure-mode thresholds: missing_depth_fraction must be at most 1")

    def describe(self) -> dict[str, str]:
        return {
            "missing_depth": f"more than {self.missing_depth_fraction:.0%} of the jaw region without depth",
            "near_border": f"open fingers within {self.border_distance_m * 1000:.0f} mm of the ROI / image border",
            "touching_neighbours": f"less than {self.clearance_m * 1000:.0f} mm clearance around the open fingers",
            "tilted_surface": f"surface normal more than {self.tilt_deg:.0f}° from the viewing ray",
            "width_near_limit": f"contact width within {self.width_margin_m * 1000:.0f} mm of the gripper's limits",
        }


# --- the causes of one scene's candidates -------------------------------------------------------


def _offsets_uv(
    scene: Scene, candidates: Candidates, along_m: np.ndarray, across_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Image pixels of metric offsets in each grasp's frame, at the grasp centre's depth.

    along_m: (N, K) offsets along the closing direction; across_m: (N, K) along the jaw.
    Returns (N, K, 2) float64 pixels (u, v) and (N,) pixels per metre.
    """
    psi = candidates.angle_rad.astype(np.float64)
    e = np.stack([np.cos(psi), np.sin(psi)], axis=1)  # closing direction in the image
    p = np.stack([-np.sin(psi), np.cos(psi)], axis=1)  # along the jaw
    px_per_m = 1.0 / scene.camera.pixel_size_at(candidates.center_m[:, 2].astype(np.float64))
    uv = (
        candidates.center_uv.astype(np.float64)[:, None, :]
        + (px_per_m[:, None] * along_m)[..., None] * e[:, None, :]
        + (px_per_m[:, None] * across_m)[..., None] * p[:, None, :]
    )
    return uv, px_per_m


def _lookup(image: np.ndarray, uv: np.ndarray, outside: Any) -> np.ndarray:
    """Nearest-pixel values of ``image`` (H, W[, C]) at ``uv`` (..., 2); ``outside`` off the image."""
    h, w = image.shape[:2]
    col = np.rint(uv[..., 0]).astype(np.int64)
    row = np.rint(uv[..., 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    values = image[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)]
    mask = inside if values.ndim == inside.ndim else inside[..., None]
    return np.where(mask, values, outside)


def _grid(lo: np.ndarray, hi: np.ndarray, k: int) -> np.ndarray:
    """(N,) lower and upper bounds -> (N, k) evenly spaced values."""
    t = np.linspace(0.0, 1.0, k)
    return lo[:, None] + (hi - lo)[:, None] * t[None, :]


def roi_mask(scene: Scene, candidates: Candidates) -> np.ndarray:
    """(H, W) bool: the sampler's region of interest of these candidates, or the whole image."""
    roi = candidates.sampler.get("roi") if isinstance(candidates.sampler, dict) else None
    if roi:
        from model.sampling import RegionOfInterest

        try:
            region = RegionOfInterest(**{k: roi.get(k) for k in ("polygons_uv", "box_min_m", "box_max_m")})
        except (TypeError, ConfigError):
            region = None
        if region is not None:
            return region.mask(scene)
    return np.ones((scene.height, scene.width), bool)


def grasp_causes(
    scene: Scene, candidates: Candidates, gripper: Gripper, thresholds: CauseThresholds | None = None
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Measured values and flags of every cause for N candidates of one scene (vectorised).

    Returns (values, flags): values ``missing_depth`` (N,) fraction, ``border_distance_m`` (N,),
    ``clearance_m`` (N,), ``tilt_deg`` (N,) (NaN without depth at the centre),
    ``width_margin_m`` (N,) (distance to the nearer opening limit, negative outside the stroke);
    flags: (N,) bool per name in :data:`CAUSES`.
    """
    t = thresholds or CauseThresholds()
    n = len(candidates)
    width = candidates.width_m.astype(np.float64)
    inner = np.minimum(gripper.opening_max_m, width + PRE_GRASP_MARGIN_M) / 2
    outer = inner + gripper.finger_thickness_m
    half_jaw = np.full(n, gripper.finger_width_m / 2)

    # missing depth over the jaw region: both open fingers and the space between them
    along = _grid(-outer, outer, 15)[:, :, None].repeat(5, axis=2).reshape(n, -1)
    across = _grid(-half_jaw, half_jaw, 5)[:, None, :].repeat(15, axis=1).reshape(n, -1)
    uv, px_per_m = _offsets_uv(scene, candidates, along, across)
    missing = 1.0 - _lookup(scene.valid, uv, False).mean(axis=1)

    # footprint of the open fingers and a clearance band around them, sampled more densely
    # near the fingers (quadratic spacing: about 1 mm steps at 3-4 mm from a finger)
    band = CLEARANCE_SEARCH_M
    t2 = np.linspace(0.0, 1.0, 21)[1:] ** 2
    side = np.concatenate([_grid(inner, outer, 4), outer[:, None] + band * t2[None, :]], axis=1)
    jaw = np.concatenate([_grid(-half_jaw, half_jaw, 5), half_jaw[:, None] + band * t2[None, ::2]], axis=1)
    jaw = np.concatenate([jaw, -jaw[:, 5:]], axis=1)
    along = np.concatenate([side, -side], axis=1)[:, :, None].repeat(jaw.shape[1], axis=2).reshape(n, -1)
    across = jaw[:, None, :].repeat(2 * side.shape[1], axis=1).reshape(n, -1)
    uv, _ = _offsets_uv(scene, candidates, along, across)
    distance_to_finger = np.hypot(
        np.maximum(np.maximum(inner[:, None] - np.abs(along), np.abs(along) - outer[:, None]), 0.0),
        np.maximum(np.abs(across) - half_jaw[:, None], 0.0),
    )
    depth = _lookup(scene.depth, uv, np.float32(np.inf))
    valid = _lookup(scene.valid, uv, False)
    tip_depth = candidates.center_m[:, 2].astype(np.float64) + min(t.insertion_m, gripper.finger_depth_m)
    obstacle = valid & (depth < tip_depth[:, None])
    clearance = np.where(obstacle, distance_to_finger, band).min(axis=1)

    # distance of the finger footprint (distance_to_finger == 0) to the ROI / image border
    inside = np.zeros((scene.height + 2, scene.width + 2), np.uint8)
    inside[1:-1, 1:-1] = roi_mask(scene, candidates)
    to_border_px = cv2.distanceTransform(inside, cv2.DIST_L2, 5)[1:-1, 1:-1]
    on_finger = distance_to_finger <= 1e-9
    border_px = np.where(on_finger, _lookup(to_border_px, uv, np.float32(0.0)), np.inf).min(axis=1)
    border_m = border_px / px_per_m

    # surface tilt at the centre, from the point map: per axis the one-sided difference with the
    # smaller depth step, so a centre next to a step (the part's rim) sees its own surface
    points = scene.point_map()
    r = np.maximum(2.0, half_jaw * px_per_m / 2)
    c = candidates.center_uv.astype(np.float64)
    zeros = np.zeros(n)
    nan3 = np.float32(np.nan)
    centre = _lookup(points, c, nan3).astype(np.float64)
    tangents = []
    for step in (np.stack([r, zeros], axis=1), np.stack([zeros, r], axis=1)):  # two axes
        forward = _lookup(points, c + step, nan3).astype(np.float64) - centre
        backward = centre - _lookup(points, c - step, nan3).astype(np.float64)
        use_forward = ~(np.abs(forward[:, 2]) > np.abs(backward[:, 2]))  # NaN-safe: NaN backward -> forward
        tangents.append(np.where(use_forward[:, None], forward, backward))
    normal = np.cross(tangents[0], tangents[1])
    if isinstance(scene.camera, TelecentricCamera):
        ray = np.broadcast_to([0.0, 0.0, 1.0], (n, 3))
    else:
        ray = candidates.center_m.astype(np.float64)
    cos = np.abs(np.einsum("nk,nk->n", normal, ray)) / np.maximum(
        np.linalg.norm(normal, axis=1) * np.linalg.norm(ray, axis=1), 1e-12
    )
    tilt = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    tilt = np.where(np.isfinite(normal).all(axis=1), tilt, np.nan)

    margin = np.minimum(width - gripper.opening_min_m, gripper.opening_max_m - width)
    values = {
        "missing_depth": missing,
        "border_distance_m": border_m,
        "clearance_m": clearance,
        "tilt_deg": tilt,
        "width_margin_m": margin,
    }
    with np.errstate(invalid="ignore"):
        flags = {
            "missing_depth": missing > t.missing_depth_fraction,
            "near_border": border_m < t.border_distance_m,
            "touching_neighbours": clearance < t.clearance_m,
            "tilted_surface": tilt > t.tilt_deg,  # NaN (no depth) -> False; missing_depth covers it
            "width_near_limit": margin < t.width_margin_m,
        }
    return values, flags


# --- label errors -------------------------------------------------------------------------------


def likely_label_errors(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Confident learning for two classes: where the model confidently contradicts the label.

    scores: (N,) P(feasible); labels: (N,) 0/1. The per-class threshold is the mean predicted
    probability of a class over the candidates labelled with it (``t_feasible`` = mean score of
    the feasible-labelled, ``t_infeasible`` = mean of 1 - score over the infeasible-labelled). A
    candidate labelled infeasible with score >= ``t_feasible``, or labelled feasible with
    1 - score >= ``t_infeasible``, is a likely error. Returns (indices sorted most confident
    first, their margins, thresholds); the margin is how far past the threshold the score lies.
    """
    p = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels).astype(bool)
    if not y.any() or y.all():
        return np.zeros(0, np.int64), np.zeros(0), {"feasible": float("nan"), "infeasible": float("nan")}
    t_feasible = float(p[y].mean())
    t_infeasible = float((1 - p[~y]).mean())
    margin = np.where(y, (1 - p) - t_infeasible, p - t_feasible)
    flagged = np.flatnonzero(margin >= 0)
    order = flagged[np.argsort(-margin[flagged], kind="stable")]
    return order, margin[order], {"feasible": t_feasible, "infeasible": t_infeasible}


# --- the report ---------------------------------------------------------------------------------


@dataclass
class FailureReport:
    """Everything :func:`failure_report` found; ``to_dict`` is the ``binpick report --json`` output.

    ids, scene_id, label, score: (N,) per evaluated candidate; values / flags: per cause, (N,).
    """

    model: dict[str, Any]
    database: str
    scope: str
    threshold: float
    labels: TrainingLabels
    score: np.ndarray
    values: dict[str, np.ndarray]
    flags: dict[str, np.ndarray]
    thresholds: CauseThresholds
    skipped_scenes: list[str] = field(default_factory=list)

    @property
    def predicted(self) -> np.ndarray:
        return self.score >= self.threshold

    @property
    def false_positive(self) -> np.ndarray:
        return self.predicted & (self.labels.label == 0)

    @property
    def false_negative(self) -> np.ndarray:
        return ~self.predicted & (self.labels.label == 1)

    def confusion(self) -> dict[str, int]:
        y = self.labels.label == 1
        return {
            "true_positive": int((self.predicted & y).sum()),
            "false_positive": int(self.false_positive.sum()),
            "false_negative": int(self.false_negative.sum()),
            "true_negative": int((~self.predicted & ~y).sum()),
        }

    def _ids(self, mask: np.ndarray) -> list[str]:
        return list(id_to_hex(self.labels.ids[mask]))

    def _group(self, mask: np.ndarray, errors: np.ndarray) -> dict[str, Any]:
        hits = mask & errors
        total = int(errors.sum())
        return {"count": int(hits.sum()), "share": _ratio(int(hits.sum()), total), "ids": self._ids(hits)}

    def causes(self) -> dict[str, Any]:
        fp, fn = self.false_positive, self.false_negative
        wrong = fp | fn
        descriptions = self.thresholds.describe()
        out: dict[str, Any] = {}
        for name in CAUSES:  # five causes, not candidates
            flag = self.flags[name]
            n_with = int(flag.sum())
            out[name] = {
                "description": descriptions[name],
                "candidates": n_with,
                "share_of_candidates": _ratio(n_with, len(flag)),
                "error_rate": _ratio(int((wrong & flag).sum()), n_with),
                "error_rate_without": _ratio(int((wrong & ~flag).sum()), int((~flag).sum())),
                "false_positives": self._group(flag, fp),
                "false_negatives": self._group(flag, fn),
            }
        none = ~np.any(np.stack([self.flags[c] for c in CAUSES]), axis=0) if len(fp) else np.zeros(0, bool)
        out["none_of_these"] = {
            "description": "errors with none of the causes above (look at the crops)",
            "candidates": int(none.sum()),
            "share_of_candidates": _ratio(int(none.sum()), len(none)),
            "error_rate": _ratio(int((wrong & none).sum()), int(none.sum())),
            "error_rate_without": _ratio(int((wrong & ~none).sum()), int((~none).sum())),
            "false_positives": self._group(none, fp),
            "false_negatives": self._group(none, fn),
        }
        return out

    def label_errors(self) -> dict[str, Any]:
        order, margin, thresholds = likely_label_errors(self.score, self.labels.label)
        rows = {
            "id": self._ids(order) if len(order) else [],
            "scene_id": self.labels.scene_id[order].tolist(),
            "label": np.where(self.labels.label[order] == 1, "feasible", "infeasible").tolist(),
            "score": np.round(self.score[order], 4).tolist(),
            "margin": np.round(margin, 4).tolist(),
            "operators": self.labels.operators[order].tolist(),
        }
        return {
            "method": "confident learning: score past the mean predicted probability of the other class",
            "thresholds": thresholds,
            "count": len(order),
            "share": _ratio(len(order), len(self.score)),
            "by_cause": self._label_errors_by_cause(order),
            "candidates": [dict(zip(rows, values, strict=True)) for values in zip(*rows.values(), strict=True)],
        }

    def _label_errors_by_cause(self, order: np.ndarray) -> dict[str, Any]:
        """Cause -> candidates with it, likely label errors among them and their share, ranked by
        that share (a stratum whose labels the model contradicts most comes first)."""
        flagged = np.zeros(len(self.score), bool)
        flagged[order] = True
        rows = {}
        for name in CAUSES:  # five causes, not candidates
            flag = self.flags[name]
            rows[name] = {
                "candidates": int(flag.sum()),
                "label_errors": int((flag & flagged).sum()),
                "share": _ratio(int((flag & flagged).sum()), int(flag.sum())),
                "share_without": _ratio(int((~flag & flagged).sum()), int((~flag).sum())),
            }
        ranked = sorted(rows, key=lambda k: -(rows[k]["share"] or 0.0))
        return {name: rows[name] for name in ranked}

    def per_scene(self) -> dict[str, Any]:
        """Scene id -> candidates, false positives, false negatives, error rate (worst scenes first)."""
        names, index = np.unique(self.labels.scene_id, return_inverse=True)
        count = np.bincount(index, minlength=len(names))
        fp = np.bincount(index, weights=self.false_positive, minlength=len(names)).astype(int)
        fn = np.bincount(index, weights=self.false_negative, minlength=len(names)).astype(int)
        order = np.argsort(-(fp + fn) / np.maximum(count, 1), kind="stable")
        return {
            str(names[k]): {
                "candidates": int(count[k]),
                "false_positives": int(fp[k]),
                "false_negatives": int(fn[k]),
                "error_rate": _ratio(int(fp[k] + fn[k]), int(count[k])),
            }
            for k in order.tolist()  # a loop over scenes
        }

    def to_dict(self) -> dict[str, Any]:
        y = self.labels.label
        metrics: dict[str, Any] = quality_metrics(self.score, y) if len(y) else {}
        c = self.confusion()
        metrics["accuracy"] = _ratio(c["true_positive"] + c["true_negative"], len(y))
        return json_safe(
            {
                "model": self.model,
                "database": self.database,
                "scope": self.scope,
                "threshold": self.threshold,
                "label_rule": self.labels.rule.to_dict(),
                "counts": {
                    "candidates": len(y),
                    "feasible": int(y.sum()),
                    "infeasible": int(len(y) - y.sum()),
                    "scenes": len(self.labels.scenes()),
                },
                "metrics": metrics,
                "confusion": self.confusion(),
                "errors": {
                    "false_positives": self._ids(self.false_positive),
                    "false_negatives": self._ids(self.false_negative),
                },
                "causes": self.causes(),
                "per_scene": self.per_scene(),
                "label_errors": self.label_errors(),
                "skipped_scenes": self.skipped_scenes,
            }
        )


def _ratio(a: int, b: int) -> float | None:
    return round(a / b, 4) if b else None


def held_out_scenes(meta: dict[str, Any]) -> list[str] | None:
    """The validation scenes a ``binpick retrain`` recorded in a checkpoint's JSON, or None.

    Scenes the model or a retrained ancestor trained on are left out.
    """
    retrain = meta.get("training", {}).get("retrain")
    if isinstance(retrain, dict) and isinstance(retrain.get("validation_scenes"), list):
        seen = set(retrain.get("trained_on_scenes", []))
        return [str(s) for s in retrain["validation_scenes"] if s not in seen]
    return None


def failure_report(
    store: LabelStore,
    model_dir: Path | str,
    scope: Scope = "held_out",
    threshold: float = 0.5,
    rule: LabelRule | None = None,
    thresholds: CauseThresholds | None = None,
    gripper: Gripper | None = None,
    skip_missing: bool = True,
    folds: int = 0,
    fold_epochs: int = 3,
    threads: int | None = None,
    log: Callable[[str], None] | None = None,
    scenes: list[str] | None = None,
) -> FailureReport:
    """Score the labelled candidates in scope with the model at ``model_dir`` and group its errors.

    gripper: for the geometric causes (default: the gripper stored with the model). Scenes whose
    files are missing are skipped and listed (``skip_missing``), or raise.
    folds: with k >= 2, cross-validation by scene instead: every labelled candidate is scored by
    a fine-tune of the model (``fold_epochs`` epochs) on the other k - 1 folds of scenes
    (:func:`annotator.cross_validation.out_of_fold_scores`), so the confusion matrix, the causes and the
    likely label errors cover all labels with out-of-sample scores (Cleanlab's setting). k
    fine-tunes cost k retrains.
    scenes: judge the labelled candidates of these scene ids instead of the model's own scope
    (to compare a parent with its child on the child's held-out scenes).
    """
    from model.checkpoint import model_version
    from model.inference import load_model

    if not 0.0 < threshold < 1.0:
        raise ConfigError(f"threshold must lie in (0, 1), got {threshold}")
    if folds < 0 or folds == 1:
        raise ConfigError(f"folds must be 0 (no cross-validation) or >= 2, got {folds}")
    model_dir = Path(model_dir)
    model = load_model(model_dir)
    gripper = gripper or model.gripper
    if gripper is None:
        raise ReportError(f"{model_dir}: the checkpoint names no complete gripper; give one (--gripper FILE)")
    labels = training_labels(store, rule or LabelRule())
    held = held_out_scenes(model.checkpoint.meta())
    if scenes is not None and not folds:
        labels = labels.subset(np.isin(labels.scene_id, scenes))
        scope_text = f"the labelled candidates of {len(scenes)} given scene(s)"
    elif folds:
        scope_text = f"all labelled candidates, out-of-fold scores of {folds} fine-tunes (folds by scene)"
    elif scope == "held_out" and held is not None:
        labels = labels.subset(np.isin(labels.scene_id, held))
        scope_text = f"held out: the {len(held)} validation scene(s) of the model's retrain"
    elif scope == "held_out":
        scope_text = "all labelled candidates (the model was not retrained on this database)"
    else:
        scope_text = "all labelled candidates (training scenes included: errors are understated there)"
    if len(labels) == 0:
        raise ReportError(
            f"{store.path}: no labelled candidates in scope ({scope_text}); judge all labels with --all "
            "or by cross-validation with --folds K"
        )

    scores: list[np.ndarray] = []
    images: list[np.ndarray] = []
    parts: list[TrainingLabels] = []
    values: dict[str, list[np.ndarray]] = {}
    flags: dict[str, list[np.ndarray]] = {}
    skipped: list[str] = []
    for item in labelled_scenes(store, labels, skipped if skip_missing else None):  # a loop over scenes
        crops = extract_crops(item.scene, item.candidates, model.crop)
        if folds:
            images.append(crops.images.astype(np.float16))
        else:
            scores.append(model.score_crops(crops.images))
        v, f = grasp_causes(item.scene, item.candidates, gripper, thresholds)
        for k, a in v.items():
            values.setdefault(k, []).append(a)
        for k, a in f.items():
            flags.setdefault(k, []).append(a)
        parts.append(item.labels)
    if not parts:
        raise ReportError(f"{store.path}: every scene in scope is missing on disk ({len(skipped)} scene(s))")
    evaluated = _concat_labels(parts, labels)
    values_all = {k: np.concatenate(a) for k, a in values.items()}
    flags_all = {k: np.concatenate(a) for k, a in flags.items()}
    if folds:
        from annotator.cross_validation import out_of_fold_scores

        score = out_of_fold_scores(
            model_dir, np.concatenate(images), evaluated.label, evaluated.scene_id, folds, fold_epochs,
            threads=threads, log=log,
        )  # fmt: skip
        scored = np.isfinite(score)
        if not scored.any():
            raise ReportError(f"{store.path}: no fold had labels of both classes to train on")
        if not scored.all():
            scope_text += f"; {int((~scored).sum())} candidates of one-class folds left out"
        evaluated = evaluated.subset(scored)
        values_all = {k: a[scored] for k, a in values_all.items()}
        flags_all = {k: a[scored] for k, a in flags_all.items()}
        score = score[scored]
    else:
        score = np.concatenate(scores).astype(np.float64)
    return FailureReport(
        model={"path": str(model_dir), "version": model_version(model_dir)},
        database=str(store.path),
        scope=scope_text,
        threshold=float(threshold),
        labels=evaluated,
        score=score,
        values=values_all,
        flags=flags_all,
        thresholds=thresholds or CauseThresholds(),
        skipped_scenes=skipped,
    )


def _concat_labels(parts: list[TrainingLabels], like: TrainingLabels) -> TrainingLabels:
    return TrainingLabels(
        ids=np.concatenate([p.ids for p in parts]),
        label=np.concatenate([p.label for p in parts]),
        scene_id=np.concatenate([p.scene_id for p in parts]),
        operators=np.concatenate([p.operators for p in parts]),
        labelled_at=np.concatenate([p.labelled_at for p in parts]),
        sources=np.concatenate([p.sources for p in parts]),
        rule=like.rule,
        left_out=dict(like.left_out),
    )
