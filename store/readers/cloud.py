"""Point clouds (PCD, PLY) -> Scene: organized ones keep their grid, unorganized ones are projected."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from store.camera import PinholeCamera, TelecentricCamera
from store.errors import SceneFormatError
from store.readers import common, projection, sidecar
from store.readers.options import ReadOptions
from store.readers.tiff import FIT_TOLERANCE_PX
from store.scene import Scene, SceneSource


def source_and_sidecar(path: Path, fmt: str, raw: bytes) -> tuple[SceneSource, sidecar.Sidecar | None]:
    """The SceneSource of a cloud file of bytes ``raw`` (hashed with its sidecar, if any) and that sidecar."""
    side = sidecar.find(path)
    return SceneSource(path, fmt, common.sha256_bytes(raw, *([side.raw] if side else []))), side


def organized(
    points: np.ndarray, colours: np.ndarray | None, path: Path, options: ReadOptions, source: SceneSource,
    side: sidecar.Sidecar | None,
) -> Scene:  # fmt: skip
    """(H, W, 3) float32 metres camera frame (NaN holes) -> Scene; intrinsics given or fitted."""
    h, w, _ = points.shape
    intrinsics = sidecar.Intrinsics.of(options.camera) if options.camera else (side.intrinsics if side else None)
    if intrinsics is not None:
        camera = intrinsics.camera(w, h)
    else:
        fx, fy, cx, cy, rms = common.fit_pinhole(points, path)
        if not (rms <= FIT_TOLERANCE_PX and fx > 0 and fy > 0):
            raise SceneFormatError(
                f"{path}: organized cloud is not in a pinhole camera frame (fit RMS {rms:.2f} px); "
                "give the camera (--fx --fy --cx --cy)"
            )
        camera = PinholeCamera(w, h, fx, fy, cx, cy)
    T = side.T_world_camera if side else None
    return common.scene_from_points(points, camera, source, T, colours, path)


def unorganized(
    points: np.ndarray, colours: np.ndarray | None, path: Path, options: ReadOptions, source: SceneSource,
    side: sidecar.Sidecar | None,
) -> Scene:  # fmt: skip
    """(N, 3) float32 metres camera frame -> Scene through the given camera (z-buffer projection)."""
    camera = options.camera
    if camera is None and side is not None and side.intrinsics is not None:
        intr = side.intrinsics
        if intr.width is None or intr.height is None:
            raise SceneFormatError(f"{side.path}: an unorganized cloud needs the image width and height too")
        camera = intr.camera(intr.width, intr.height)
    if camera is None:
        raise SceneFormatError(
            f"{path}: unorganized cloud of {len(points):,} points: give the camera to project it through "
            "(--fx --fy --cx --cy [--width --height], or --pixel-size-m for a telecentric top view)"
        )
    if not np.isfinite(points).all(axis=1).any():
        raise SceneFormatError(f"{path}: cloud has no finite point")
    if isinstance(camera, TelecentricCamera) and options.fit_view:
        try:
            camera = projection.fit_telecentric_view(points, camera.pixel_size_m)
        except ValueError as error:
            raise SceneFormatError(f"{path}: {error}") from None
    if camera.width * camera.height > common.MAX_PIXELS:
        raise SceneFormatError(
            f"{path}: a {camera.width}x{camera.height} image to project into is more than the "
            f"{common.MAX_PIXELS:,} pixels binpick allocates"
        )
    depth, image = projection.project_to_depth(points, camera, colours)
    if not (depth > 0).any():
        raise SceneFormatError(f"{path}: no point of the cloud lands in the {camera.width}x{camera.height} image")
    T = side.T_world_camera if side else None
    return common.scene_from_depth(depth, camera, source, T, image, path)


def unit_from_magnitude(points: np.ndarray) -> float:
    """Metres per file unit guessed from magnitudes: a median |z| above 20 means millimetres."""
    z = np.abs(points[:, 2][np.isfinite(points[:, 2])])
    return 0.001 if z.size and float(np.median(z)) > 20.0 else 1.0
