"""Where one client's camera looks: the sensor's viewpoint, turning and panning to a candidate.

Functions of viser's camera handle (``position``, ``look_at``, ``up_direction``, ``fov`` in radians,
``aspect``); every point is in the display's world frame, metres.
"""

from __future__ import annotations

import numpy as np
import viser

#: for this long after connecting, the view is turned to the selection again if the browser moved it
CAMERA_SETTLE_S = 3.0
#: a selection inside this fraction of the view's half-width and half-height does not move the camera
IN_VIEW_MARGIN = 0.8
#: the view is pulled in to at most this distance from the selected candidate, metres
VIEW_DISTANCE_M = 0.30
#: turned to a candidate, the view looks down on it at most this far from the vertical (degrees),
#: so it sees into the bin from above instead of through a wall
MAX_TILT_DEG = 30.0


def look_from(cam: viser.CameraHandle, position: np.ndarray, look_at: np.ndarray) -> None:
    """Put ``cam`` at ``position`` (3,), looking at ``look_at`` (3,), +z up."""
    cam.up_direction = (0.0, 0.0, 1.0)
    cam.position = position
    cam.look_at = look_at


def in_view(cam: viser.CameraHandle, point_world: np.ndarray, margin: float = IN_VIEW_MARGIN) -> bool:
    """True when ``point_world`` (3,) lies in the inner part of ``cam``'s view (``margin``: the
    fraction of the half-width and half-height that counts), in front of the camera."""
    position = np.asarray(cam.position, np.float64)
    forward = np.asarray(cam.look_at, np.float64) - position
    if np.linalg.norm(forward) < 1e-9:
        return False
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(cam.up_direction, np.float64))
    if np.linalg.norm(right) < 1e-9:
        return False
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(point_world, np.float64) - position
    depth = float(rel @ forward)
    if depth <= 1e-6:
        return False
    half_h = np.tan(float(cam.fov) / 2) * margin
    half_w = half_h * max(float(cam.aspect), 1e-3)
    return abs(float(rel @ right)) / depth <= half_w and abs(float(rel @ up)) / depth <= half_h


def from_above(offset: np.ndarray, max_tilt_deg: float = MAX_TILT_DEG, toward: np.ndarray | None = None) -> np.ndarray:
    """(3,) unit direction from a point to the camera: ``offset``'s, tilted up to at most
    ``max_tilt_deg`` from +z (the world's up); straight up when level. ``toward``: (2,) a
    horizontal direction (e.g. from the point to the bin's middle) the camera leans to instead of
    ``offset``'s, so near a wall it looks from inside the bin, not over the wall."""
    d = np.asarray(offset, np.float64) / max(float(np.linalg.norm(offset)), 1e-12)
    tilt = np.radians(max_tilt_deg)
    lean = d[:2] if toward is None else np.asarray(toward, np.float64)[:2]
    if toward is None and d[2] >= np.cos(tilt):
        return d
    horizontal = float(np.linalg.norm(lean))
    if horizontal < 1e-9:
        return np.array([0.0, 0.0, 1.0])
    tilt = min(tilt, float(np.arccos(np.clip(d[2], -1.0, 1.0))))  # never more tilted than it was
    return np.array([*(lean / horizontal * np.sin(tilt)), np.cos(tilt)])


def turn_to(
    cam: viser.CameraHandle,
    point_world: np.ndarray,
    max_distance_m: float = VIEW_DISTANCE_M,
    middle_world: np.ndarray | None = None,
) -> None:
    """Turn ``cam`` to ``point_world`` (3,) from above (:func:`from_above`), leaning towards
    ``middle_world`` (3,: the scene's middle; None: the camera's own side), pulled in to
    ``max_distance_m`` from it at most."""
    offset = np.asarray(cam.position, np.float64) - point_world
    dist = min(float(np.linalg.norm(offset)), max_distance_m)
    toward = None
    if middle_world is not None:
        lean = (np.asarray(middle_world, np.float64) - point_world)[:2]
        toward = lean if float(np.linalg.norm(lean)) > 0.02 else None  # at the middle: keep the side
    cam.up_direction = (0.0, 0.0, 1.0)
    cam.position = point_world + from_above(offset, toward=toward) * dist
    cam.look_at = point_world


def pan_to(cam: viser.CameraHandle, point_world: np.ndarray) -> None:
    """Shift ``cam`` so it looks at ``point_world`` (3,) from the same distance and angle."""
    shift = np.asarray(point_world, np.float64) - np.asarray(cam.look_at, np.float64)
    cam.position = np.asarray(cam.position, np.float64) + shift
    cam.look_at = point_world
