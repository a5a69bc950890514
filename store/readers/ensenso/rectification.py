"""Undistortion and rectification maps of an Ensenso calibration, onto padded canvases.

**Padding** (``StereoMatching/Padding``, default true): both images are rectified onto canvases
wider than the image, so every column is matched over the whole disparity range, whether it is
negative, positive or straddles zero (:func:`canvas`); without it OpenCV leaves the first
``MinimumDisparity + NumberOfDisparities`` and the last ``-MinimumDisparity`` columns empty (the
whole right bin of the shared N35 capture). Matches that fall where the other camera's sensor saw
nothing are dropped (:func:`store.readers.ensenso.matching.disparity`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from store.readers.ensenso.calibration import StereoCalibration


def _scaled(P: np.ndarray, s: float) -> np.ndarray:
    """Camera matrix for an image scaled by ``s`` (pixel centres map as (x + 0.5) * s - 0.5)."""
    Ps = P.copy()
    Ps[:2] *= s
    Ps[0, 2] = (P[0, 2] + 0.5) * s - 0.5
    Ps[1, 2] = (P[1, 2] + 0.5) * s - 0.5
    return Ps


@dataclass(frozen=True)
class Canvas:
    """Where the matcher's images sit: left-canvas column ``x_left + left``, right-canvas column
    ``x_right + right``, both ``width`` columns wide (matching resolution).

    A disparity ``d = x_left - x_right`` is ``d + left - right`` on the canvases.
    """

    left: int
    right: int
    width: int


def canvas(calib: StereoCalibration, pad: bool) -> Canvas:
    """The canvas of the JSON's ``StereoMatching/Padding``: every column sees the whole disparity range.

    OpenCV's SGBM matches a left column ``c`` only when ``c - maxD >= 0`` and ``c - minD < width``
    for its range ``[minD, maxD)``: without padding the first ``maxD`` and the last ``-minD``
    columns get no depth. Padded, the left image is rectified ``N = NumberOfDisparities`` columns
    to the right (it spans ``x_left`` in ``[-N, w)``) and the right image ``N + minD`` columns
    (``x_right`` in ``[-maxD, w - minD)``, exactly the columns any left pixel can match), on
    canvases ``w + N`` wide. The canvas range is then ``[0, N)`` for any range, negative, positive
    or straddling zero, and every left column ``0..w-1`` sits at ``N..N+w-1``, inside SGBM's band.
    The canvases are sampled from the raw images, not repeated edge pixels, so a match beyond the
    rectified image's edge is a real one where the raw sensor saw it; matches outside what the
    sensor saw are dropped.
    """
    w = round(calib.size[0] * calib.scaling)
    if not pad:
        return Canvas(0, 0, w)
    n = calib.num_disparities
    return Canvas(n, n + calib.min_disparity, w + n)


@dataclass(frozen=True)
class RectificationMaps:
    """Fixed-point remap maps of one calibration and canvas.

    left_full: the left image at full size (the Scene's intensity and depth grid); left, right:
    both images at the matching resolution on ``canvas``; left_seen, right_seen: (h, canvas.width)
    bool, True where the canvas samples the sensor.
    """

    left_full: tuple[np.ndarray, np.ndarray]
    left: tuple[np.ndarray, np.ndarray]
    right: tuple[np.ndarray, np.ndarray]
    left_seen: np.ndarray
    right_seen: np.ndarray
    canvas: Canvas


_MAPS: dict[tuple[str, Canvas], RectificationMaps] = {}


def rectification_maps(calib: StereoCalibration, where: Canvas | None = None) -> RectificationMaps:
    """The remap maps of ``calib`` onto ``where`` (default: no padding), cached per calibration and canvas."""
    where = where or canvas(calib, pad=False)
    key = (calib.key(), where)
    if key not in _MAPS:
        w, h = calib.size
        s = calib.scaling
        small = (where.width, round(h * s))

        def maps(i: int, P: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
            return cv2.initUndistortRectifyMap(calib.K[i], calib.D[i], calib.R[i], P, size, cv2.CV_16SC2)

        def shifted(i: int, columns: int) -> np.ndarray:
            P = _scaled(calib.P[i], s)
            P[0, 2] += columns
            return P

        def seen(m: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
            ones = np.ones((h, w), np.uint8)
            return cv2.remap(ones, *m, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0

        left_full = maps(0, calib.P[0], (w, h))
        plain = s == 1.0 and where == Canvas(0, 0, w)
        left = left_full if plain else maps(0, shifted(0, where.left), small)
        right = maps(1, shifted(1, where.right), small)
        if len(_MAPS) > 8:
            _MAPS.clear()
        _MAPS[key] = RectificationMaps(left_full, left, right, seen(left), seen(right), where)
    return _MAPS[key]
