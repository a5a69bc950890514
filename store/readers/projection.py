"""Unorganized point cloud -> depth image, through a camera model the user gives (z-buffer)."""

from __future__ import annotations

import numpy as np

from store.camera import Camera, TelecentricCamera


def fit_telecentric_view(points: np.ndarray, pixel_size_m: float, margin_px: int = 1) -> TelecentricCamera:
    """A telecentric camera whose image just covers the x/y extent of ``points`` (N, 3), metres."""
    finite = points[np.isfinite(points).all(axis=1)]
    lo, hi = finite[:, :2].min(axis=0), finite[:, :2].max(axis=0)
    size = np.floor((hi - lo) / pixel_size_m).astype(np.int64) + 1 + 2 * margin_px
    cx, cy = margin_px - lo / pixel_size_m
    return TelecentricCamera(int(size[0]), int(size[1]), pixel_size_m, float(cx), float(cy))


def project_to_depth(
    points: np.ndarray, camera: Camera, colours: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Z-buffer projection of camera-frame points.

    points: (N, 3) float metres, camera frame (NaN rows are skipped); camera: its width and
    height are the image size; colours: optional (N, 3) uint8.
    Returns depth (H, W) float32 metres (0 where no point lands; the nearest point wins) and the
    colour of the winning points (H, W, 3) uint8 (or ``None``).
    """
    points = np.asarray(points)
    keep = np.isfinite(points).all(axis=1) & (points[:, 2] > 0)  # depth 0 means "missing" in a Scene
    idx = np.flatnonzero(keep)
    uv = np.rint(camera.project(points[idx].astype(np.float64))).astype(np.int64)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
    idx, uv = idx[inside], uv[inside]
    pixel = uv[:, 1] * camera.width + uv[:, 0]
    z = points[idx, 2].astype(np.float32)
    order = np.lexsort((z, pixel))  # by pixel, nearest first
    first = np.ones(len(order), dtype=bool)
    first[1:] = pixel[order][1:] != pixel[order][:-1]
    winners = order[first]
    depth = np.zeros(camera.width * camera.height, dtype=np.float32)
    depth[pixel[winners]] = z[winners]
    image = None
    if colours is not None:
        flat = np.zeros((camera.width * camera.height, 3), dtype=np.uint8)
        flat[pixel[winners]] = colours[idx[winners]]
        image = flat.reshape(camera.height, camera.width, 3)
    return depth.reshape(camera.height, camera.width), image
