"""Where a scene's camera frame sits in viser's world (z up), and colour maps.

Everything a scene shows lives under one frame node placed at ``T_world_camera``; a scene
without a world link (identity) is turned so the camera looks straight down (-z), the way an
operator looks into a bin.
"""

from __future__ import annotations

import numpy as np
import viser.transforms as vtf

#: camera looking down: x right, y down the image -> world -y, z forward -> world -z
LOOK_DOWN = np.diag([1.0, -1.0, -1.0, 1.0])


def display_pose(T_world_camera: np.ndarray) -> np.ndarray:
    """(4, 4) pose of the camera frame in viser's world for a scene's ``T_world_camera``."""
    T = np.asarray(T_world_camera, dtype=np.float64)
    return LOOK_DOWN.copy() if np.allclose(T, np.eye(4)) else T


def wxyz_position(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) pose -> (quaternion wxyz (4,), translation (3,)) as viser takes them."""
    return vtf.SO3.from_matrix(np.asarray(T)[:3, :3]).wxyz, np.asarray(T)[:3, 3].copy()


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) pose to (..., 3) points."""
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


_TURBO = np.array(
    [
        [48, 18, 59],
        [70, 107, 227],
        [40, 187, 236],
        [49, 242, 153],
        [162, 252, 60],
        [237, 208, 58],
        [251, 128, 34],
        [208, 47, 5],
        [122, 4, 3],
    ],
    dtype=np.float64,
)
_RED_GREEN = np.array([[215, 48, 39], [252, 141, 89], [254, 224, 139], [145, 207, 96], [26, 152, 80]], np.float64)


def colormap(values: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """(N,) floats in [0, 1] -> (N, 3) uint8 colours, piecewise linear through ``stops`` (K, 3)."""
    t = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0), 0.0, 1.0) * (len(stops) - 1)
    lo = np.minimum(np.floor(t).astype(np.int64), len(stops) - 2)
    f = (t - lo)[:, None]
    return np.rint(stops[lo] * (1 - f) + stops[lo + 1] * f).astype(np.uint8)


def turbo(values: np.ndarray) -> np.ndarray:
    """Depth-like colour map (blue near -> red far), (N,) -> (N, 3) uint8."""
    return colormap(values, _TURBO)


def score_colors(scores: np.ndarray) -> np.ndarray:
    """Score colour map: red (0) -> yellow (0.5) -> green (1), (N,) -> (N, 3) uint8."""
    return colormap(scores, _RED_GREEN)


def hex_color(rgb: np.ndarray | tuple[int, int, int]) -> str:
    r, g, b = (int(c) for c in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"
