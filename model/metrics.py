"""Held-out metrics of both training stages, numpy only.

Stage 1 (quality): average precision, ROC-AUC, accuracy at 0.5, expected calibration error.
Stage 2 (approach): pixel error of the heatmap peak and the angle between the predicted and the
labelled 3D approach vectors, in degrees.
"""

from __future__ import annotations

import numpy as np

from model.approach import PEAK, decode_dots, heatmap_probabilities


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the precision-recall curve as the mean precision at each positive (step-wise, no interpolation).

    scores: (N,) any real; labels: (N,) 0/1. NaN when there is no positive. Tied scores are
    taken as one threshold.
    """
    scores, labels = _check(scores, labels)
    n_pos = int(labels.sum())
    if n_pos == 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    s, y = scores[order], labels[order]
    tp = np.cumsum(y)
    fp = np.cumsum(1 - y)
    last_of_tie = np.r_[s[1:] != s[:-1], True]
    tp, fp = tp[last_of_tie], fp[last_of_tie]
    precision = tp / np.maximum(tp + fp, 1)
    recall = tp / n_pos
    d_recall = np.diff(np.r_[0.0, recall])
    return float(np.sum(precision * d_recall))


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Probability that a random positive scores above a random negative (ties count 1/2); NaN for one class."""
    scores, labels = _check(scores, labels)
    n_pos = int(labels.sum())
    n_neg = len(labels) - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(scores, kind="stable")
    s = scores[order]
    ranks = np.empty(len(s), dtype=np.float64)
    # average ranks over ties (1-based)
    _, first, counts = np.unique(s, return_index=True, return_counts=True)
    mean_rank = first + (counts + 1) / 2.0
    ranks[order] = np.repeat(mean_rank, counts)
    rank_sum = ranks[labels == 1].sum()
    return float((rank_sum - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def accuracy(probabilities: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> float:
    """Fraction of (probability >= threshold) == label."""
    p, y = _check(probabilities, labels)
    return float(np.mean((p >= threshold) == (y == 1))) if len(y) else float("nan")


def expected_calibration_error(probabilities: np.ndarray, labels: np.ndarray, bins: int = 10) -> float:
    """Sum over equal-width probability bins of (bin fraction) x |mean label - mean probability|."""
    p, y = _check(probabilities, labels)
    if len(p) == 0:
        return float("nan")
    index = np.clip((p * bins).astype(np.int64), 0, bins - 1)
    count = np.bincount(index, minlength=bins).astype(np.float64)
    sum_p = np.bincount(index, weights=p, minlength=bins)
    sum_y = np.bincount(index, weights=y.astype(np.float64), minlength=bins)
    used = count > 0
    gap = np.abs(sum_y[used] / count[used] - sum_p[used] / count[used])
    return float(np.sum(count[used] / len(p) * gap))


def quality_metrics(probabilities: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """The stage-1 metrics of (N,) probabilities against (N,) 0/1 labels."""
    return {
        "average_precision": average_precision(probabilities, labels),
        "roc_auc": roc_auc(probabilities, labels),
        "accuracy_at_0_5": accuracy(probabilities, labels),
        "expected_calibration_error": expected_calibration_error(probabilities, labels),
        "positive_fraction": float(np.mean(labels)) if len(labels) else float("nan"),
        "count": len(labels),
    }


def crop_plane_approach(dot_uv: np.ndarray, crop_size: int, metres_per_px: float, length_m: float) -> np.ndarray:
    """Approach vectors in the crop's frame from crop pixels of the dot, by an orthographic lift.

    The crop frame: x along the closing direction (crop +u), y along crop +v, z away from the
    camera. The dot is the tip of v projected; offsets from the crop centre scale by
    ``metres_per_px``; the tip lies on the camera side (z < 0) at distance ``length_m``; the
    closing component is removed, as in METHOD.md. dot_uv: (N, 2) -> (N, 3) unit vectors.
    """
    centre = (crop_size - 1) / 2.0
    offset = (np.asarray(dot_uv, dtype=np.float64) - centre) * metres_per_px
    planar = np.minimum(np.linalg.norm(offset, axis=1), length_m)
    z = -np.sqrt(np.maximum(length_m**2 - planar**2, 0.0))
    v = np.stack([np.zeros(len(offset)), offset[:, 1], z], axis=1)
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 3), (N, 3) -> (N,) angles in degrees."""
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


def approach_metrics(
    logits: np.ndarray,
    target_uv: np.ndarray,
    metres_per_px: float | None,
    length_m: float | None,
    decode: str = PEAK,
) -> dict[str, float]:
    """Stage-2 metrics of (N, S, S) decoder logits against (N, 2) labelled pixels (col, row).

    The dots are read as the model reads them (``decode``, :func:`model.approach.decode_dots`).
    Pixel error: Euclidean distance of the dot from the label. Angle error: between the lifted
    approach vectors of dot and label (:func:`crop_plane_approach`), when the crop's metric scale
    and the approach length are known, with mean, median and p90, also on the labels more than
    3 px from the centre (``deviating_*``: where the label is not the analytic direction).
    ``centre_baseline_*``: the same errors of the trivial prediction "the dot at the crop centre"
    (the analytic direction, most upward perpendicular to the stroke), the number a trained
    decoder has to beat.
    """
    target = np.asarray(target_uv, dtype=np.float64)
    dots = decode_dots(heatmap_probabilities(logits, decode), decode) if len(target) else np.zeros((0, 2))
    err_px = np.linalg.norm(dots - target, axis=1)
    out: dict[str, float] = {
        "peak_error_px_mean": float(err_px.mean()) if len(err_px) else float("nan"),
        "peak_error_px_median": float(np.median(err_px)) if len(err_px) else float("nan"),
        "count": len(err_px),
    }
    s = np.shape(logits)[-1]
    centre = np.full(dots.shape, (s - 1) / 2)  # the trivial prediction, the crop centre (23.5 for 48 px)
    if len(err_px):
        out["centre_baseline_peak_error_px_mean"] = float(np.linalg.norm(centre - target, axis=1).mean())
    if metres_per_px and length_m and len(err_px):
        truth = crop_plane_approach(target, s, metres_per_px, length_m)
        angle = angle_between_deg(crop_plane_approach(dots, s, metres_per_px, length_m), truth)
        baseline = angle_between_deg(crop_plane_approach(centre, s, metres_per_px, length_m), truth)
        deviating = np.linalg.norm(target - (s - 1) / 2, axis=1) > 3.0
        for prefix, values in (("angle_error_deg", angle), ("centre_baseline_angle_error_deg", baseline)):
            out[f"{prefix}_mean"] = float(values.mean())
            out[f"{prefix}_median"] = float(np.median(values))
            out[f"{prefix}_p90"] = float(np.percentile(values, 90))
            if deviating.any():
                out[f"deviating_{prefix}_mean"] = float(values[deviating].mean())
                out[f"deviating_{prefix}_p90"] = float(np.percentile(values[deviating], 90))
        out["deviating_count"] = int(deviating.sum())
    return out


def _check(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    y = np.asarray(labels).reshape(-1).astype(np.int64)
    if s.shape != y.shape:
        raise ValueError(f"scores {s.shape} and labels {y.shape} differ in length")
    return s, y
