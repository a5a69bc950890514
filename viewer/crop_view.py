"""The crop the CNN sees, as an RGB image with the grasp's jaws and the predicted approach dot."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from annotator.grasps import SceneGrasps, Scorer

DISPLAY_PX = 192
JAW_RGB = (40, 220, 80)
DOT_RGB = (255, 40, 40)


def render_crop(
    crop: np.ndarray, contacts_crop: np.ndarray | None, jaw_px: float, peak_crop: np.ndarray | None
) -> np.ndarray:
    """(S, S) float crop -> (DISPLAY_PX, DISPLAY_PX, 3) uint8: grey depth, green jaws, red dot.

    contacts_crop: (2, 2) crop pixels (u, v) of the two contacts, or None; jaw_px: jaw length in
    crop pixels; peak_crop: (2,) crop pixels of the predicted approach dot, or None / NaN.
    """
    c = np.asarray(crop, dtype=np.float32)
    finite = c[np.isfinite(c)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    grey = np.nan_to_num((c - lo) / max(hi - lo, 1e-6) * 255.0).astype(np.uint8)
    s = DISPLAY_PX / c.shape[1]
    img = cv2.resize(cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB), (DISPLAY_PX, DISPLAY_PX), interpolation=cv2.INTER_NEAREST)
    if contacts_crop is not None and np.all(np.isfinite(contacts_crop)):
        p = np.asarray(contacts_crop, dtype=np.float64) * s
        d = p[1] - p[0]
        jaw = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9) * (jaw_px * s / 2)
        corners = [p[0] - jaw, p[0] + jaw, p[1] + jaw, p[1] - jaw]
        pts = np.rint(np.array(corners)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], isClosed=True, color=JAW_RGB, thickness=1)
        for a, b in ((corners[0], corners[1]), (corners[2], corners[3])):
            cv2.line(img, tuple(np.rint(a).astype(int)), tuple(np.rint(b).astype(int)), JAW_RGB, 3)
    if peak_crop is not None and np.all(np.isfinite(peak_crop)):
        u, v = round(float(peak_crop[0]) * s), round(float(peak_crop[1]) * s)
        cv2.circle(img, (u, v), 6, DOT_RGB, -1)
        cv2.circle(img, (u, v), 6, (255, 255, 255), 1)
    return img


def candidate_crop(grasps: SceneGrasps, index: int, scorer: Scorer) -> np.ndarray:
    """Candidate ``index``'s crop as ``scorer`` sees it, with its jaws and (with a model) the
    predicted dot: (DISPLAY_PX, DISPLAY_PX, 3) uint8; an (8, 8, 3) black image when the scorer takes
    no crops (the sampler's quality)."""
    c = grasps.candidates
    detail = grasps.detail(index, scorer)
    if detail.crops is None:
        return np.zeros((8, 8, 3), np.uint8)
    contacts = None
    jaw = 0.0
    if detail.image_to_crop is not None:
        A = detail.image_to_crop[0]
        contacts = c.contacts_uv[index].astype(np.float64) @ A[:, :2].T + A[:, 2]
        jaw = float(c.finger_px[index]) * float(np.linalg.norm(A[:, 0]))
    peak = None if detail.peak_crop is None else detail.peak_crop[0]
    return render_crop(detail.crops[0], contacts, jaw, peak)
