"""Unorganized point cloud -> depth image, through a camera model the user gives (z-buffer)."""

from __future__ import annotations

import numpy as np

from store.camera import Camera, TelecentricCamera
from store.readers.common import MAX_PIXELS


def fit_telecentric_view(points: np.ndarray, pixel_size_m: float, margin_px: int = 1) -> TelecentricCamera:
    """A telecentric camera whose image just covers the x/y extent of ``points`` (N, 3), metres.

    Raises ``ValueError`` when that image would exceed :data:`MAX_PIXELS` (a stray far-off point).
    """
    finite = points[np.isfinite(points).all(axis=1)].astype(np.float64)
    lo, hi = finite[:, :2].min(axis=0), finite[:, :2].max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        extent = np.floor((hi - lo) / pixel_size_m) + 1 + 2 * margin_px
    if not (np.isfinite(extent).all() and float(np.prod(extent)) <= MAX_PIXELS):
        raise ValueError(
            f"the cloud spans {hi[0] - lo[0]:.4g} x {hi[1] - lo[1]:.4g} m: at {pixel_size_m:g} m per pixel that is more "
            f"than the {MAX_PIXELS:,} pixels binpick allocates (give --width --height, or a larger --pixel-size-m)"
        )
    size = extent.astype(np.int64)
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
    with np.errstate(over="ignore", invalid="ignore"):  # far-off points project to huge or inf pixels
        uv_f = np.rint(camera.project(points[idx].astype(np.float64)))
    inside = (uv_f[:, 0] >= 0) & (uv_f[:, 0] < camera.width) & (uv_f[:, 1] >= 0) & (uv_f[:, 1] < camera.height)
    idx, uv = idx[inside], uv_f[inside].astype(np.int64)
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
