"""Ensenso telecentric renders (``Images/RenderPointMap``): world-frame values -> a top-view camera.

A render is an orthographic top view: each pixel is one ``pixel_size`` step in world x and y,
values are **world** coordinates (z up, millimetres in the file). binpick's telecentric camera
looks along its own +z, so a render becomes a camera hovering above the scene and looking
down (camera z = -world z), and ``T_world_camera`` records where it hovers:

- xyz renders: the world x/y of each pixel says how the image axes run; the pixel size can be
  recovered from them, and a render whose rows run along the same sign as its columns (which
  no right-handed downward camera can see) is flipped vertically, intensity with it.
- z renders: image x along world x, image rows along world -y (the usual map view), the
  principal point as given (default pixel (0, 0) at world x = y = 0).

The camera plane is put 10 mm above the highest point, so every depth is positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from store.camera import TelecentricCamera
from store.errors import SceneFormatError

#: gap between the highest point and the (arbitrary) plane of a render's camera, metres
CAMERA_CLEARANCE_M = 0.01
#: how far the render's x/y step may differ from the given pixel size (relative)
STEP_TOLERANCE = 0.02


@dataclass(frozen=True)
class TopView:
    """A render in camera terms: depth (H, W) metres, points (H, W, 3) or None, camera, pose."""

    depth: np.ndarray
    points: np.ndarray | None
    camera: TelecentricCamera
    T_world_camera: np.ndarray
    flipped: bool


def _fit_line(coordinate: np.ndarray, values: np.ndarray) -> tuple[float, float, float]:
    """Least squares values = slope * coordinate + offset -> (slope, offset, RMS residual)."""
    a = np.stack([coordinate, np.ones_like(coordinate)], axis=1)
    (slope, offset), *_ = np.linalg.lstsq(a, values, rcond=None)
    rms = float(np.sqrt(np.mean((a @ (slope, offset) - values) ** 2)))
    return float(slope), float(offset), rms


def grid_steps(world_m: np.ndarray, path: Path | str = "render") -> tuple[float, float, float, float, float]:
    """Per-pixel world x step along columns and y step along rows of an xyz render.

    world_m: (H, W, 3) metres. Returns (x slope, x offset, y slope, y offset, RMS / |slope|).
    """
    valid = np.isfinite(world_m).all(axis=-1)
    if valid.sum() < 3:
        raise SceneFormatError(f"{path}: telecentric render has fewer than 3 valid pixels")
    v, u = np.nonzero(valid)
    a, b, rx = _fit_line(u.astype(np.float64), world_m[..., 0][valid].astype(np.float64))
    c, d, ry = _fit_line(v.astype(np.float64), world_m[..., 1][valid].astype(np.float64))
    scale = max(min(abs(a), abs(c)), 1e-12)
    return a, b, c, d, max(rx, ry) / scale


def looks_like_render(world_m: np.ndarray) -> float | None:
    """The pixel size (metres) if ``world_m`` (H, W, 3) is a telecentric render, else ``None``."""
    try:
        a, _, c, _, rel = grid_steps(world_m)
    except SceneFormatError:
        return None
    if rel < 0.5 and abs(abs(a) - abs(c)) <= STEP_TOLERANCE * abs(a) and abs(a) > 0:
        return (abs(a) + abs(c)) / 2
    return None


def _pose(sx: float, sy: float, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.diag([sx, sy, sx * sy])
    T[:3, 3] = t
    return T


def xyz_render(world_m: np.ndarray, pixel_size_m: float | None, path: Path) -> TopView:
    """(H, W, 3) world metres -> camera-frame points of a downward telecentric camera."""
    a, _, c, _, rel = grid_steps(world_m, path)
    flipped = a * c > 0
    if flipped:
        world_m = world_m[::-1]
        a, _, c, _, rel = grid_steps(world_m, path)
    size = pixel_size_m if pixel_size_m is not None else (abs(a) + abs(c)) / 2
    if rel > 0.5 or not (abs(abs(a) - size) <= STEP_TOLERANCE * size and abs(abs(c) - size) <= STEP_TOLERANCE * size):
        raise SceneFormatError(
            f"{path}: telecentric render's steps ({abs(a) * 1000:.4g} mm per column, {abs(c) * 1000:.4g} mm per row) "
            f"do not match the pixel size {size * 1000:.4g} mm"
        )
    h, w, _ = world_m.shape
    valid = np.isfinite(world_m).all(axis=-1)
    sx, sy = float(np.sign(a)), float(np.sign(c))
    # pixel (0, 0) on the camera axis: its world x/y from the fitted lines
    _, b, _, d, _ = grid_steps(world_m, path)
    z_top = float(np.max(world_m[..., 2][valid])) + CAMERA_CLEARANCE_M
    T = _pose(sx, sy, (b, d, z_top))
    camera_points = ((world_m.astype(np.float64) - T[:3, 3]) @ T[:3, :3]).astype(np.float32)
    camera_points[~valid] = np.nan
    depth = np.where(valid, camera_points[..., 2], 0).astype(np.float32)
    return TopView(depth, camera_points, TelecentricCamera(w, h, size, 0.0, 0.0), T, flipped)


def z_render(height_m: np.ndarray, camera: TelecentricCamera) -> TopView:
    """(H, W) world heights in metres (z up) -> depth of a downward camera (rows along world -y)."""
    valid = np.isfinite(height_m)
    if not valid.any():
        raise SceneFormatError("render has no valid pixel (all NaN)")
    z_top = float(np.max(height_m[valid])) + CAMERA_CLEARANCE_M
    depth = np.where(valid, (np.float64(z_top) - height_m.astype(np.float64)), 0).astype(np.float32)
    return TopView(depth, None, camera, _pose(1.0, -1.0, (0.0, 0.0, z_top)), False)
