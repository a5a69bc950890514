"""Stereo matching of rectified Ensenso images: SGBM, NxLib's post-processing, depth through ``Q``.

**NxLib's matcher settings** in the JSON, and what becomes of each:

- honoured: ``PostProcessing/UniquenessRatio`` (``uniquenessRatio``),
  ``SpeckleRemoval/RegionSize`` and ``ComponentThreshold`` (``speckleWindowSize``,
  ``speckleRange``, in pixels of the matching resolution), ``MedianFilterRadius`` (a 3x3 or 5x5
  median; OpenCV's int16 median stops at radius 2), ``Filling/RegionSize`` and ``BorderSpread``
  (:func:`fill_holes`), ``StereoMatching/ShadowingThreshold`` as the left-right check's
  tolerance (``disp12MaxDiff``, :class:`MatcherSettings`), ``Padding``, the scaled range;
- not honoured, no OpenCV equivalent: ``UniquenessOffset`` (OpenCV's uniqueness has no offset),
  ``CostScale``, ``PropagationDecay``, ``DepthChangeCost`` / ``DepthStepCost`` (NxLib's penalty
  units differ from SGBM's P1 / P2, which stay 8 / 32 x the window area),
  ``MeasurementVolume`` and ``AreaOfInterest`` (the disparity range already bounds the depth);
- ``Method`` (``SgmAlignedAndDiagonal``, 8 paths) would be OpenCV's HH mode, which measured
  slower (about 2.5x) and no better than the 5-path default (``python -m bench.matcher``).

The matching window (7 px) and the other choices the JSON does not make are
:class:`MatcherSettings`, chosen by that sweep; the README has its table.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from store.readers.ensenso.calibration import StereoCalibration
from store.readers.ensenso.rectification import Canvas, canvas, rectification_maps


@dataclass(frozen=True)
class MatcherSettings:
    """The matcher's choices that the camera JSON does not make (defaults measured on the shared
    N35 capture: ``python -m bench.matcher``).

    block_size: SGBM's matching window (odd, pixels of the matching resolution); P1 / P2 are
        8 / 32 x its area, OpenCV's usual smoothness penalties.
    mode: ``"sgbm"`` (5 paths, one pass), ``"hh"`` (8 paths, full cost volume), ``"3way"``,
        ``"hh4"``: OpenCV's ``STEREO_SGBM_MODE_*``.
    left_right: the left-right check, with the JSON's ``ShadowingThreshold`` as its tolerance:
        ``"opencv"``: SGBM's own check (``disp12MaxDiff``; on the shared capture it rejected
        nothing measurable); ``"mirror"``: the right image is matched against the left as well
        (both mirrored) and pixels whose match there found another disparity are dropped (twice
        the matching time, 2 % fewer valid pixels, a slightly better plate fit: not the default);
        ``"off"``.
    fill: run the JSON's ``PostProcessing/Filling`` (:func:`fill_holes`).
    pad: honour ``StereoMatching/Padding`` (False: never pad, OpenCV's own border).
    """

    block_size: int = 7
    mode: str = "sgbm"
    left_right: str = "opencv"
    fill: bool = True
    pad: bool = True

    def __post_init__(self) -> None:
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"block_size: expected an odd number >= 1, got {self.block_size}")
        if self.mode not in _MODES:
            raise ValueError(f"mode: expected one of {', '.join(_MODES)}, got {self.mode!r}")
        if self.left_right not in ("mirror", "opencv", "off"):
            raise ValueError(f"left_right: expected mirror, opencv or off, got {self.left_right!r}")


_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}
DEFAULT_MATCHER = MatcherSettings()


def _sgbm(calib: StereoCalibration, settings: MatcherSettings, min_disparity: int, check: bool = True):
    block = settings.block_size
    return cv2.StereoSGBM.create(
        minDisparity=min_disparity,
        numDisparities=calib.num_disparities,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        disp12MaxDiff=calib.shadowing_threshold if check and settings.left_right == "opencv" else -1,
        preFilterCap=63,
        uniquenessRatio=calib.uniqueness_ratio,
        speckleWindowSize=calib.speckle_window,
        speckleRange=calib.speckle_range,
        mode=_MODES[settings.mode],
    )


def disparity(
    left: np.ndarray,
    right: np.ndarray,
    calib: StereoCalibration,
    settings: MatcherSettings = DEFAULT_MATCHER,
    where: Canvas | None = None,
    seen: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """SGBM on rectified (scaled) images -> (disparity float32 full-res pixels, valid bool), scaled size.

    left, right: (h, where.width) uint8, rectified onto ``where`` (:func:`canvas`, default: the
    plain images); seen: their (left_seen, right_seen) masks, and a disparity is kept only where
    the left pixel and its match both sampled the sensor. Then the median filter and hole filling
    run on the ``w`` columns of the image.
    """
    where = where or Canvas(0, 0, left.shape[1])
    shift = where.left - where.right  # canvas disparity - disparity
    low = calib.min_disparity + shift
    full = _sgbm(calib, settings, low).compute(left, right)
    lo, hi = low * 16, (low + calib.num_disparities - 1) * 16
    valid = (full > lo) & (full < hi)  # the range's ends are where failed matches pile up
    target = np.rint(np.arange(full.shape[1])[None, :] - full / 16.0).astype(np.int64)  # match's column
    valid &= (target >= 0) & (target < full.shape[1])
    target = np.clip(target, 0, full.shape[1] - 1)
    rows = np.arange(full.shape[0])[:, None]
    if seen is not None:
        valid &= seen[0] & seen[1][rows, target]
    if settings.left_right == "mirror":
        from_right = _right_disparity(left, right, calib, settings, low)[rows, target]
        known = (from_right > lo) & (from_right < hi)  # where the right image found no match, no verdict
        valid &= ~known | (np.abs(from_right.astype(np.int32) - full) <= 16 * max(calib.shadowing_threshold, 1))
    w = round(calib.size[0] * calib.scaling)
    raw, valid = full[:, where.left : where.left + w], valid[:, where.left : where.left + w]
    if calib.median_radius > 0:
        marked = np.where(valid, raw, lo - 16).astype(np.int16)  # SGBM's own mark of no match
        raw = cv2.medianBlur(marked, 2 * min(calib.median_radius, 2) + 1)
        valid &= (raw > lo) & (raw < hi)
    disp = raw.astype(np.float32) / 16.0 - shift
    if settings.fill and calib.fill_region > 0:
        disp, valid = fill_holes(disp, valid, calib.fill_region, calib.fill_border_spread)
    return disp / calib.scaling, valid


def _right_disparity(
    left: np.ndarray, right: np.ndarray, calib: StereoCalibration, settings: MatcherSettings, low: int
) -> np.ndarray:
    """SGBM's int16 disparity (x16) of every right-canvas column: both canvases mirrored and swapped
    (``x_left - x_right`` is unchanged), black columns added so every column is matched."""
    before, after = max(-low, 0), max(low + calib.num_disparities, 0)

    def mirrored(image: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(
            cv2.copyMakeBorder(image, 0, 0, before, after, cv2.BORDER_CONSTANT, value=0)[:, ::-1]
        )

    disp = _sgbm(calib, settings, low, check=False).compute(mirrored(right), mirrored(left))[:, ::-1]
    return disp[:, before : before + left.shape[1]]


def fill_holes(
    disp: np.ndarray, valid: np.ndarray, max_area: int, border_spread: float
) -> tuple[np.ndarray, np.ndarray]:
    """NxLib's ``Filling``: holes of at most ``max_area`` pixels whose border disparities span at most
    ``border_spread`` pixels are filled with the mean of their border; holes touching the image
    border are left.

    disp, valid: (H, W) float32 disparity (matching resolution) and its mask; 4-connected holes.
    """
    count, labels, stats, _ = cv2.connectedComponentsWithStats((~valid).astype(np.uint8), connectivity=4)
    if count <= 1:
        return disp, valid
    h, w = valid.shape
    x, y, bw, bh, area = (stats[:, i] for i in range(5))
    small = (area <= max_area) & (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    small[0] = False  # the label of the valid pixels
    grown = cv2.dilate(np.where(small[labels], labels, 0).astype(np.float32), np.ones((3, 3), np.uint8))
    border = valid & (grown > 0)
    owner = grown[border].astype(np.int64)
    values = disp[border].astype(np.float64)
    low = np.full(count, np.inf)
    high = np.full(count, -np.inf)
    np.minimum.at(low, owner, values)
    np.maximum.at(high, owner, values)
    mean = np.bincount(owner, values, count) / np.maximum(np.bincount(owner, minlength=count), 1)
    fillable = small & (high - low <= border_spread)
    holes = fillable[labels] & ~valid
    out = disp.copy()
    out[holes] = mean[labels[holes]]
    return out, valid | holes


def _upsample(disp: np.ndarray, valid: np.ndarray, size: tuple[int, int], s: float) -> tuple[np.ndarray, np.ndarray]:
    """Scaled disparity -> full size, bilinear where all contributing pixels are valid."""
    if s == 1.0:
        return disp, valid
    d = cv2.resize(np.where(valid, disp, 0).astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
    weight = cv2.resize(valid.astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
    full_valid = weight > 0.999
    return np.where(full_valid, d / np.maximum(weight, 1e-6), 0).astype(np.float32), full_valid


def reproject(disp: np.ndarray, valid: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Full-res disparity (H, W) -> (depth (H, W) float32 metres, valid) through OpenCV's Q (mm)."""
    w_h = Q[3, 2] * disp.astype(np.float64) + Q[3, 3]
    ok = valid & (w_h > 0)
    z_mm = np.where(ok, Q[2, 3] / np.where(ok, w_h, 1.0), 0.0)
    return (z_mm * 0.001).astype(np.float32), ok & (z_mm > 0)


def reconstruct(
    left: np.ndarray, right: np.ndarray, calib: StereoCalibration, settings: MatcherSettings = DEFAULT_MATCHER
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw (H, W) uint8 images -> (depth (H, W) float32 metres, valid, left rectified image uint8)."""
    maps = rectification_maps(calib, canvas(calib, calib.padding and settings.pad))
    left_rect = cv2.remap(left, *maps.left_full, cv2.INTER_LINEAR)
    left_small = left_rect if maps.left is maps.left_full else cv2.remap(left, *maps.left, cv2.INTER_LINEAR)
    right_small = cv2.remap(right, *maps.right, cv2.INTER_LINEAR)
    disp, valid = disparity(left_small, right_small, calib, settings, maps.canvas, (maps.left_seen, maps.right_seen))
    disp, valid = _upsample(disp, valid, calib.size, calib.scaling)
    depth, valid = reproject(disp, valid, calib.Q)
    return depth, valid, left_rect
