"""A picture of a scene's ground-truth labels, to check them by eye (``binpick dataset --previews N``).

The grey image with every candidate drawn as its contact line: green feasible (with the stage-2
approach dot in blue and a line from the grasp centre to it), and infeasible ones coloured by the
first check they fail (legend in the top-left corner).
"""

from __future__ import annotations

import cv2
import numpy as np

from model.approach import project_approach
from sim.labels import REASONS, GraspLabels
from store.candidates import Candidates
from store.scene import Scene

#: BGR colour per reason (index into :data:`sim.labels.REASONS`)
COLOURS = (
    (60, 220, 60),  # feasible
    (200, 0, 200),  # no_touch
    (0, 200, 255),  # not_one_part
    (255, 255, 0),  # contact_off_part
    (0, 0, 255),  # not_antipodal
    (160, 160, 255),  # width
    (255, 140, 0),  # occluded
    (0, 120, 255),  # collision
    (0, 60, 140),  # torque
)


def label_preview(scene: Scene, candidates: Candidates, labels: GraspLabels) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of the candidates coloured by their labels."""
    if scene.intensity is not None:
        grey = scene.intensity if scene.intensity.ndim == 2 else cv2.cvtColor(scene.intensity, cv2.COLOR_RGB2GRAY)
    else:
        z = np.where(scene.valid, scene.depth, np.nan)
        lo, hi = np.nanpercentile(z, [1, 99]) if scene.valid.any() else (0.0, 1.0)
        grey = np.nan_to_num(255 * (hi - z) / max(hi - lo, 1e-9), nan=0.0).clip(0, 255).astype(np.uint8)
    image = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    ends = np.rint(candidates.contacts_uv).astype(np.int32)  # (N, 2, 2)
    for code in (*range(1, len(REASONS)), 0):  # one polylines call per reason, feasible last (on top)
        lines = ends[labels.reason == code]
        if len(lines):
            cv2.polylines(image, list(lines), False, COLOURS[code], 1, cv2.LINE_AA)
    with_v = np.flatnonzero(labels.feasible & np.all(np.isfinite(labels.approach_v), axis=1))
    if len(with_v):
        tips = project_approach(labels.approach_v[with_v], candidates.center_m[with_v].astype(np.float64), scene.camera)
        tips_px = np.rint(tips).astype(np.int32)
        to_tip = np.stack([np.rint(candidates.center_uv[with_v]).astype(np.int32), tips_px], axis=1)
        cv2.polylines(image, list(to_tip), False, (255, 80, 0), 1, cv2.LINE_AA)
        # a filled dot of radius 3 at every tip: a thick zero-length line each, in one call
        cv2.polylines(image, list(np.stack([tips_px, tips_px], axis=1)), False, (255, 80, 0), 6, cv2.LINE_AA)
    counts = labels.reason_counts()
    for row, name in enumerate(REASONS):
        y = 22 + 20 * row
        cv2.rectangle(image, (8, y - 12), (22, y + 2), COLOURS[row], -1)
        cv2.putText(
            image, f"{name} {counts[name]}", (28, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
        )
    return image
