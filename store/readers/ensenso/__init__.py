"""Ensenso file camera (``.zip``, ``.enscam`` or folder) -> one Scene per capture.

NxLib cannot run here, so depth is rebuilt as NxLib would: undistort and rectify both raw
images with the camera JSON's calibration (``cv2.initUndistortRectifyMap`` / ``remap``), match
them with OpenCV's semi-global matcher at the JSON's ``Parameters/DisparityMap/Scaling`` (0.5
on an N35, as the camera itself does) over its disparity range
(``StereoMatching/ScaledMinimumDisparity``, ``ScaledNumberOfDisparities``; else
``MinimumDisparity``, ``NumberOfDisparities`` times Scaling), upsample the disparity to full
resolution and reproject it with the JSON's ``Q`` (``Calibration/Stereo/Reprojection``). With
the JSON's ``StereoMatching/Padding`` both images are rectified onto canvases wider than the
image, so every column is matched over the whole disparity range.

The steps live in :mod:`~store.readers.ensenso.container` (the archive or folder and its
captures), :mod:`~store.readers.ensenso.calibration` (the camera JSON),
:mod:`~store.readers.ensenso.rectification` (maps and padded canvases) and
:mod:`~store.readers.ensenso.matching` (SGBM, post-processing, reprojection); their public names
are importable from ``store.readers.ensenso``.

The Scene is in the **left rectified camera frame** (metres; pinhole camera =
``Calibration/Stereo/Left/Camera``), with the rectified left image as intensity.
``ReadOptions.apply_link`` sets ``T_world_camera`` from the JSON's ``Link`` (camera -> link target).
``ReadOptions.camera`` and ``depth_scale_m`` do not apply: the file camera's calibration always wins.

A capture is ``<base>_left.png`` + ``<base>_right.png`` + ``<base>_calib.json``; flex-view
captures (``<base>_NN_left.png``) use their first image pair. Captures are ordered by base name.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from store.camera import PinholeCamera
from store.errors import SceneFormatError
from store.readers import common, ensenso_json
from store.readers.ensenso.calibration import MAX_COST_VOLUME_BYTES, StereoCalibration, parse_calibration
from store.readers.ensenso.container import (
    _CALIB,
    MAX_ARCHIVE_BYTES,
    MAX_MEMBER_BYTES,
    CaptureFiles,
    Members,
    capture_names,
    captures_in,
    decode_grey,
    is_file_camera_folder,
)
from store.readers.ensenso.matching import (
    DEFAULT_MATCHER,
    MatcherSettings,
    disparity,
    fill_holes,
    reconstruct,
    reproject,
)
from store.readers.ensenso.rectification import _MAPS as _MAPS  # the maps' cache (bench.load clears it)
from store.readers.ensenso.rectification import Canvas, RectificationMaps, canvas, rectification_maps
from store.readers.options import ReadOptions
from store.scene import Scene, SceneSource

__all__ = [
    "DEFAULT_MATCHER",
    "FORMAT",
    "MAX_ARCHIVE_BYTES",
    "MAX_COST_VOLUME_BYTES",
    "MAX_MEMBER_BYTES",
    "Canvas",
    "CaptureFiles",
    "MatcherSettings",
    "RectificationMaps",
    "StereoCalibration",
    "canvas",
    "capture_names",
    "captures_in",
    "disparity",
    "fill_holes",
    "is_file_camera_folder",
    "parse_calibration",
    "read",
    "reconstruct",
    "rectification_maps",
    "reproject",
]

FORMAT = "ensenso-filecamera"


def read(path: Path, options: ReadOptions) -> list[Scene]:
    """Every selected capture of a file camera, reconstructed (see the module docstring)."""
    members = Members(path)
    captures = captures_in(members.names)
    if not captures and any(_CALIB.match(PurePosixPath(n).name) for n in members.names):
        raise SceneFormatError(
            f"{path}: holds a camera JSON but no <base>_left.png / <base>_right.png pair "
            "(a mono camera or incomplete capture: binpick needs a stereo pair for depth)"
        )
    if not captures:
        raise SceneFormatError(
            f"{path}: no Ensenso capture inside (expected <base>_left.png, <base>_right.png and <base>_calib.json)"
        )
    selected = _select(captures, options.capture, path)
    return [_reconstruct(path, capture, members, options, len(captures) > 1) for capture in selected]


def _select(captures: list[CaptureFiles], capture: str | int | None, path: Path) -> list[CaptureFiles]:
    if capture is None:
        return captures
    if isinstance(capture, int) or capture.isdigit():
        index = int(capture)
        if index >= len(captures):
            raise SceneFormatError(f"{path}: capture index {index} out of range (it holds {len(captures)})")
        return [captures[index]]
    chosen = [c for c in captures if c.base == capture]
    if not chosen:
        names = ", ".join(c.base for c in captures)
        raise SceneFormatError(f"{path}: no capture named {capture!r} (it holds {names})")
    return chosen


def _reconstruct(path: Path, capture: CaptureFiles, members: Members, options: ReadOptions, multi: bool) -> Scene:
    calib_raw = members.read(capture.calib, limit=ensenso_json.MAX_JSON_BYTES)
    where = f"{path}: {capture.calib}" if members.archive is not None or path.is_dir() else str(path)
    node = ensenso_json.parse_json(calib_raw, where)
    calib = parse_calibration(node, where)
    left_raw, right_raw = members.read(capture.left), members.read(capture.right)
    left = decode_grey(left_raw, capture.left, path, calib.size)
    right = decode_grey(right_raw, capture.right, path, calib.size)
    depth, _, left_rect = reconstruct(left, right, calib)  # depth is 0 where invalid
    P = calib.P[0]
    camera = PinholeCamera(calib.size[0], calib.size[1], *(float(P[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2))))
    T = ensenso_json.link_to_matrix(node, where) if options.apply_link else None
    if options.apply_link and T is None:
        raise SceneFormatError(f"{where}: --apply-link given, but the camera JSON has no Link")
    source = SceneSource(
        path, FORMAT, common.sha256_bytes(left_raw, right_raw, calib_raw), capture.base if multi else None
    )
    return common.scene_from_depth(depth, camera, source, T, left_rect, path)
