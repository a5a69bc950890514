"""TIFF scenes: Ensenso point maps, telecentric renders and one-channel float depth images.

- 3 channels, float: an XYZ point map in **millimetres**, NaN where missing (Ensenso
  ``SaveImage`` of ``Images/PointMap``), or, when the camera is telecentric (a sidecar with
  ``pixel_size_m`` or a telecentric camera in :class:`ReadOptions`), a telecentric xyz render.
- 1 channel, float: a depth image. Pinhole: intrinsics from a sidecar or ReadOptions, values in
  metres unless ``depth_scale_m`` says otherwise. Telecentric: a z render in millimetres
  (Ensenso ``RenderPointMap``) unless ``depth_scale_m`` says otherwise.

Point-map intrinsics come, first match wins, from ReadOptions.camera, ``<stem>_calib.json`` (an
Ensenso camera node: the rectified left camera), another sidecar (see :mod:`store.readers.sidecar`),
or a least-squares fit to the points themselves (which must then be in the camera frame).
A real Ensenso point map is in the ``Link`` target frame when the camera JSON has a link: it is
brought back to the camera frame, and ``T_world_camera`` becomes the link. A ``<stem>_left.png``
(or ``<stem>_intensity.png``) of the same size becomes the intensity image.
"""

from __future__ import annotations

import io
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import tifffile

from store.camera import PinholeCamera, TelecentricCamera
from store.errors import SceneFormatError
from store.readers import common, ensenso_json, sidecar, telecentric
from store.readers.options import ReadOptions
from store.scene import Scene, SceneSource

POINTMAP_FORMAT = "pointmap-tiff"
TELECENTRIC_FORMAT = "telecentric-tiff"
DEPTH_FORMAT = "depth-tiff"
#: pixels a fitted pinhole model may miss by (RMS) before a point map counts as not camera-frame
FIT_TOLERANCE_PX = 0.5


def read(path: Path, options: ReadOptions) -> list[Scene]:
    raw = common.read_bytes(path)
    array = _decode(path, raw)
    side = sidecar.find(path)
    hash_parts = [raw] + ([side.raw] if side else [])
    intrinsics = sidecar.Intrinsics.of(options.camera) if options.camera else (side.intrinsics if side else None)
    intensity, intensity_raw = common.registered_image(path, array.shape[:2])
    if intensity_raw is not None:
        hash_parts.append(intensity_raw)
    h, w = array.shape[:2]
    T = side.T_world_camera if side else None
    camera_frame_file = side is not None and ("binpick_format" in side.data or "binpick" in side.data)

    def source(fmt: str) -> SceneSource:
        return SceneSource(path, fmt, common.sha256_bytes(*hash_parts))

    if array.ndim == 3:
        points = common.to_metres(array, 0.001)
        if intrinsics is not None and intrinsics.model == "telecentric":
            if camera_frame_file:
                camera = intrinsics.camera(w, h)
                return [common.scene_from_points(points, camera, source(TELECENTRIC_FORMAT), T, intensity, path)]
            return [
                _render_scene(telecentric.xyz_render(points, intrinsics.pixel_size_m, path), source, intensity, path)
            ]
        points, T = _to_camera_frame(points, side, T, path)
        if intrinsics is not None:
            camera = intrinsics.camera(w, h)
        else:
            camera = _fitted_camera(points, path)
            if camera is None:
                return [_render_scene(telecentric.xyz_render(points, None, path), source, intensity, path)]
        return [common.scene_from_points(points, camera, source(POINTMAP_FORMAT), T, intensity, path)]
    if intrinsics is None:
        raise SceneFormatError(
            f"{path}: a one-channel float TIFF is a depth image; give its camera "
            "(--fx --fy --cx --cy, or --pixel-size-m) or a sidecar JSON/YAML with the intrinsics"
        )
    is_render = intrinsics.model == "telecentric"
    scale = options.depth_scale_m or (side.depth_scale_m if side else None) or (0.001 if is_render else 1.0)
    values = common.to_metres(array, scale)
    camera = intrinsics.camera(w, h)
    if is_render and not camera_frame_file:
        assert isinstance(camera, TelecentricCamera)
        try:
            view = telecentric.z_render(values, camera)
        except SceneFormatError as error:
            raise SceneFormatError(f"{path}: {error}") from None
        return [_render_scene(view, source, intensity, path)]
    fmt = TELECENTRIC_FORMAT if is_render else DEPTH_FORMAT
    return [common.scene_from_depth(values, camera, source(fmt), T, intensity, path)]


def _render_scene(view: telecentric.TopView, source, intensity: np.ndarray | None, path: Path) -> Scene:
    """Scene of a world-frame telecentric render (flipping the intensity with the render)."""
    if intensity is not None and view.flipped:
        intensity = np.ascontiguousarray(intensity[::-1])
    src = source(TELECENTRIC_FORMAT)
    if view.points is not None:
        return common.scene_from_points(view.points, view.camera, src, view.T_world_camera, intensity, path)
    return common.scene_from_depth(view.depth, view.camera, src, view.T_world_camera, intensity, path)


@contextmanager
def _tifffile_silenced() -> Iterator[None]:
    """Drop tifffile's log records meanwhile: a broken file is reported once, as a SceneFormatError."""
    log = logging.getLogger("tifffile")

    def drop(record: logging.LogRecord) -> bool:
        return False

    log.addFilter(drop)
    try:
        yield
    finally:
        log.removeFilter(drop)


def _decode(path: Path, raw: bytes) -> np.ndarray:
    """The first image of a TIFF as (H, W) or (H, W, 3) float, checked before allocating."""
    try:
        with _tifffile_silenced(), tifffile.TiffFile(io.BytesIO(raw), name=path.name) as tif:
            page = tif.pages[0]
            shape, dtype = tuple(page.shape), np.dtype(page.dtype)
            channels = min(shape) if len(shape) == 3 else 1  # (H, W, C) or planar (C, H, W)
            common.check_pixels(path, int(np.prod(shape)) // max(channels, 1) if shape else 0)
            array = page.asarray()  # type: ignore[union-attr]
    except SceneFormatError:
        raise
    except Exception as error:  # tifffile raises many kinds on truncated or corrupt files
        raise SceneFormatError(f"{path}: not a readable TIFF ({error})") from None
    if array.ndim == 3 and array.shape[0] in (1, 3) and array.shape[-1] not in (1, 3):
        array = np.moveaxis(array, 0, -1)  # planar (C, H, W) -> (H, W, C)
    if array.ndim == 3 and array.shape[-1] == 1:
        array = array[..., 0]
    if not np.issubdtype(dtype, np.floating):
        raise SceneFormatError(f"{path}: expected a float TIFF (point map or depth), got {dtype} {shape}")
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[-1] == 3)):
        raise SceneFormatError(f"{path}: expected 1 channel (depth) or 3 channels (XYZ), got shape {array.shape}")
    return array


def _to_camera_frame(
    points: np.ndarray, side: sidecar.Sidecar | None, T: np.ndarray | None, path: Path
) -> tuple[np.ndarray, np.ndarray | None]:
    """Undo an Ensenso ``Link`` (points in the link target frame) unless binpick wrote the file."""
    if side is None or "Calibration" not in side.data:
        return points, T
    binpick = side.data.get("binpick")
    if isinstance(binpick, dict) and binpick.get("point_map_frame") == "camera":
        return points, T
    link = ensenso_json.link_to_matrix(side.data, side.path)
    if link is None or np.allclose(link, np.eye(4)):
        return points, T
    R, t = link[:3, :3], link[:3, 3]
    camera_points = ((points.astype(np.float64) - t) @ R).astype(np.float32)  # R^T (p - t), row vectors
    return camera_points, link


def _fitted_camera(points: np.ndarray, path: Path) -> PinholeCamera | None:
    """Pinhole intrinsics fitted to a camera-frame point map; ``None`` for a telecentric render."""
    h, w, _ = points.shape
    fx, fy, cx, cy, rms = common.fit_pinhole(points, path)
    if rms <= FIT_TOLERANCE_PX and fx > 0 and fy > 0:
        return PinholeCamera(w, h, fx, fy, cx, cy)
    if telecentric.looks_like_render(points) is not None:
        return None
    raise SceneFormatError(
        f"{path}: point map is neither in a pinhole camera frame (fit RMS {rms:.2f} px) nor a telecentric "
        "render; give the camera (--fx --fy --cx --cy, or --pixel-size-m) or a <stem>_calib.json"
    )
