"""Synthetic Ensenso file cameras: rectified textured stereo pairs of known disparity, and their camera JSON."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from store.readers.ensenso_json import column_major

F_PX = 400.0
BASELINE_MM = 100.0


def camera_json(
    width: int, height: int, min_disparity: int, num_disparities: int, scaling: float, offset: float
) -> dict:
    """A camera node whose rectification is the identity (no distortion, both cameras share K).

    Depth is ``F_PX * BASELINE_MM / (d + offset)`` mm for a disparity ``d = x_left - x_right``.
    """
    K = np.array([[F_PX, 0, width / 2 - 0.5], [0, F_PX, height / 2 - 0.5], [0, 0, 1]])
    Q = np.array(
        [[1, 0, 0, -K[0, 2]], [0, 1, 0, -K[1, 2]], [0, 0, 0, F_PX], [0, 0, 1 / BASELINE_MM, offset / BASELINE_MM]]
    )
    side = {"Camera": column_major(K), "Distortion": [0.0] * 5}
    stereo = {"Camera": column_major(K), "Rotation": column_major(np.eye(3))}
    return {
        "Sensor": {"Size": [width, height]},
        "Calibration": {
            "Monocular": {"Left": side, "Right": side},
            "Stereo": {"Left": stereo, "Right": stereo, "Reprojection": column_major(Q)},
        },
        "Parameters": {
            "DisparityMap": {
                "Scaling": scaling,
                "StereoMatching": {
                    "MinimumDisparity": min_disparity,
                    "NumberOfDisparities": num_disparities,
                    "Padding": True,
                    "ShadowingThreshold": 1,
                },
                "PostProcessing": {
                    "UniquenessRatio": 10,
                    "MedianFilterRadius": 1,
                    "SpeckleRemoval": {"RegionSize": 150, "ComponentThreshold": 3},
                    "Filling": {"RegionSize": 150, "BorderSpread": 3},
                },
            }
        },
    }


def textured_pair(width: int, height: int, band_disparities: list[int], seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) uint8 images of fronto-parallel bands of rows, band ``i`` at disparity
    ``band_disparities[i]``: ``right[y, x - d] == left[y, x]`` wherever both exist."""
    margin = max(abs(d) for d in band_disparities) + 8
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (height, width + 2 * margin)).astype(np.float32), (0, 0), 1.5)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    left = texture[:, margin : margin + width].copy()
    right = np.empty_like(left)
    bands = np.array_split(np.arange(height), len(band_disparities))
    for rows, d in zip(bands, band_disparities, strict=True):
        right[rows] = texture[rows, margin + d : margin + d + width]
    return left, right


def write_file_camera(
    folder: Path,
    band_disparities: list[int],
    min_disparity: int,
    num_disparities: int,
    scaling: float,
    size: tuple[int, int] = (256, 96),
) -> Path:
    """A folder file camera ``cap_left.png`` / ``cap_right.png`` / ``cap_calib.json``; returns the folder."""
    width, height = size
    left, right = textured_pair(width, height, band_disparities)
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "cap_left.png"), left)
    cv2.imwrite(str(folder / "cap_right.png"), right)
    node = camera_json(width, height, min_disparity, num_disparities, scaling, offset=-min_disparity + 50.0)
    (folder / "cap_calib.json").write_text(json.dumps(node))
    return folder


def expected_depth_m(d: int, min_disparity: int) -> float:
    return F_PX * BASELINE_MM / (d - min_disparity + 50.0) / 1000.0
