"""The crop the CNN sees, as an RGB image with the grasp rectangle and the predicted approach dot."""

from __future__ import annotations

import cv2
import numpy as np

from store.candidates import Candidates
from store.scene import Scene

DISPLAY_PX = 192
#: crop side in multiples of the rectangle's width when the model gives no crop of its own
FALLBACK_SCALE = 2.5


def fallback_crop(scene: Scene, candidates: Candidates, index: int, size: int = 96) -> tuple[np.ndarray, float]:
    """A depth crop centred on the candidate, rotated so its closing direction is horizontal.

    Returns (crop (size, size) float32 in [0, 1] (near = bright), crop pixels per image pixel).
    Used only when no model is loaded (the model's own crops are shown otherwise).
    """
    cu, cv_ = (float(a) for a in candidates.center_uv[index])
    side_px = max(float(candidates.width_px[index]) * FALLBACK_SCALE, 8.0)
    scale = size / side_px
    M = cv2.getRotationMatrix2D((cu, cv_), float(np.degrees(candidates.angle_rad[index])), scale)
    M[:, 2] += (size / 2 - cu, size / 2 - cv_)
    depth = np.where(scene.valid, scene.depth, np.nan).astype(np.float32)
    crop = cv2.warpAffine(depth, M, (size, size), flags=cv2.INTER_NEAREST, borderValue=np.nan)
    z = float(candidates.center_m[index, 2])
    band = max(float(candidates.width_m[index]), 0.02)
    img = np.clip(0.5 - (crop - z) / (2 * band), 0.0, 1.0)
    return np.nan_to_num(img, nan=0.0).astype(np.float32), scale


def render_crop(
    crop: np.ndarray,
    rect_width_px: float | None,
    rect_height_px: float | None,
    peak_crop: np.ndarray | None,
) -> np.ndarray:
    """(S, S) float crop -> (DISPLAY_PX, DISPLAY_PX, 3) uint8: grey depth, green rectangle, red dot.

    rect_width_px / rect_height_px: the grasp rectangle (horizontal, centred) in crop pixels;
    peak_crop: (2,) crop pixels (u, v) of the predicted approach dot, or None / NaN.
    """
    c = np.asarray(crop, dtype=np.float32)
    lo, hi = float(np.nanmin(c)), float(np.nanmax(c))
    grey = np.nan_to_num((c - lo) / max(hi - lo, 1e-6) * 255.0).astype(np.uint8)
    s = DISPLAY_PX / c.shape[1]
    img = cv2.resize(cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB), (DISPLAY_PX, DISPLAY_PX), interpolation=cv2.INTER_NEAREST)
    mid = DISPLAY_PX / 2
    if rect_width_px and rect_height_px:
        w, h = rect_width_px * s / 2, rect_height_px * s / 2
        cv2.rectangle(img, (int(mid - w), int(mid - h)), (int(mid + w), int(mid + h)), (40, 220, 80), 2)
    if peak_crop is not None and np.all(np.isfinite(peak_crop)):
        u, v = float(peak_crop[0]) * s, float(peak_crop[1]) * s
        cv2.circle(img, (round(u), round(v)), 6, (255, 40, 40), -1)
        cv2.circle(img, (round(u), round(v)), 6, (255, 255, 255), 1)
    return img
