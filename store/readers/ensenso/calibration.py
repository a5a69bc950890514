"""The stereo calibration and matcher parameters of an Ensenso camera JSON (:class:`StereoCalibration`)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from store.errors import SceneFormatError
from store.readers import common, ensenso_json

#: the most memory stereo matching may take for its cost volume (the real N35 capture needs 0.22 GiB)
MAX_COST_VOLUME_BYTES = 2 * 2**30


@dataclass(frozen=True)
class StereoCalibration:
    """What reconstruction needs from the camera JSON; lengths in millimetres."""

    size: tuple[int, int]
    K: tuple[np.ndarray, np.ndarray]
    D: tuple[np.ndarray, np.ndarray]
    R: tuple[np.ndarray, np.ndarray]
    P: tuple[np.ndarray, np.ndarray]
    Q: np.ndarray
    scaling: float
    min_disparity: int
    num_disparities: int
    uniqueness_ratio: int
    speckle_window: int
    speckle_range: int
    median_radius: int
    padding: bool = True
    shadowing_threshold: int = 1
    fill_region: int = 0
    fill_border_spread: float = 0.0

    def key(self) -> str:
        digest = hashlib.sha256(repr((*self.size, self.scaling)).encode())
        for array in (*self.K, *self.D, *self.R, *self.P):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()


def parse_calibration(node: dict[str, Any], where: str) -> StereoCalibration:
    """Typed calibration from an Ensenso camera node; a missing key raises naming it."""
    size_value = ensenso_json.image_size(node, "Sensor/Size", where)
    sides = ("Left", "Right")
    K = tuple(ensenso_json.camera_matrix(node, f"Calibration/Monocular/{s}/Camera", where) for s in sides)
    D = tuple(ensenso_json.distortion(node, f"Calibration/Monocular/{s}/Distortion", where) for s in sides)
    R = tuple(ensenso_json.matrix(node, f"Calibration/Stereo/{s}/Rotation", (3, 3), where) for s in sides)
    P = tuple(ensenso_json.camera_matrix(node, f"Calibration/Stereo/{s}/Camera", where) for s in sides)
    Q = ensenso_json.matrix(node, "Calibration/Stereo/Reprojection", (4, 4), where)
    dm = "Parameters/DisparityMap"
    scaling = ensenso_json.number(node, f"{dm}/Scaling", where) if ensenso_json.has(node, f"{dm}/Scaling") else 1.0
    if not 0.1 <= scaling <= 1.0:
        raise SceneFormatError(f"{where}: {dm}/Scaling must be in [0.1, 1], got {scaling}")
    width, height = int(size_value[0]), int(size_value[1])
    common.check_pixels(Path(str(where)), width * height)
    min_d = ensenso_json.number(node, f"{dm}/StereoMatching/MinimumDisparity", where)
    num_d = ensenso_json.number(node, f"{dm}/StereoMatching/NumberOfDisparities", where)
    if not 0 < num_d <= width:
        raise SceneFormatError(
            f"{where}: {dm}/StereoMatching/NumberOfDisparities must be in 1..{width} (the image width), got {num_d:g}"
        )
    if not abs(min_d) < width:
        raise SceneFormatError(
            f"{where}: {dm}/StereoMatching/MinimumDisparity must be within +-{width} (the image width), got {min_d:g}"
        )
    min_scaled, num_scaled = _scaled_range(node, min_d, num_d, scaling, where)
    # SGBM's int16 costs over the padded canvas (see canvas())
    cost_volume = (round(width * scaling) + num_scaled) * round(height * scaling) * num_scaled * 2
    if cost_volume > MAX_COST_VOLUME_BYTES:
        raise SceneFormatError(
            f"{where}: stereo matching {width}x{height} at Scaling {scaling:g} over {num_d:g} disparities needs "
            f"{cost_volume / 2**30:.1f} GiB, more than binpick allows ({MAX_COST_VOLUME_BYTES / 2**30:.0f} GiB)"
        )
    pp, sm = f"{dm}/PostProcessing", f"{dm}/StereoMatching"

    def optional(key: str, default: float, limit: float = 1e6) -> float:
        value = ensenso_json.number(node, key, where) if ensenso_json.has(node, key) else default
        if not 0 <= value <= limit:
            raise SceneFormatError(f"{where}: {key} must be in 0..{limit:g}, got {value:g}")
        return value

    return StereoCalibration(
        size=(width, height),
        K=K, D=D, R=R, P=P, Q=Q,  # type: ignore[arg-type]
        scaling=scaling,
        min_disparity=min_scaled,
        num_disparities=num_scaled,
        uniqueness_ratio=int(optional(f"{pp}/UniquenessRatio", 10, 100)),
        speckle_window=int(optional(f"{pp}/SpeckleRemoval/RegionSize", 150)),
        speckle_range=int(optional(f"{pp}/SpeckleRemoval/ComponentThreshold", 2)),
        median_radius=int(optional(f"{pp}/MedianFilterRadius", 0)),
        padding=_flag(node, f"{sm}/Padding", where),
        shadowing_threshold=int(optional(f"{sm}/ShadowingThreshold", 1, 1000)),
        fill_region=int(optional(f"{pp}/Filling/RegionSize", 0)),
        fill_border_spread=optional(f"{pp}/Filling/BorderSpread", 0, 1000),
    )  # fmt: skip


def _flag(node: dict[str, Any], key: str, where: str, default: bool = True) -> bool:
    if not ensenso_json.has(node, key):
        return default
    value = ensenso_json.get(node, key, where)
    if not isinstance(value, bool):
        raise SceneFormatError(f"{where}: {key} must be true or false, got {value!r}")
    return value


def _scaled_range(node: dict[str, Any], min_d: float, num_d: float, scaling: float, where: str) -> tuple[int, int]:
    """(minimum disparity, number of disparities) at the matching resolution, in its pixels.

    The JSON's ``ScaledMinimumDisparity`` / ``ScaledNumberOfDisparities`` (NxLib's own rounding:
    -191 for -380 at 0.5) where given and within 2 px of the full-size values times ``Scaling``
    (a file whose Scaling was edited afterwards falls back to the product); the number is rounded
    up to a multiple of 16, as OpenCV needs.
    """
    sm = "Parameters/DisparityMap/StereoMatching"
    low, count = float(np.floor(min_d * scaling)), num_d * scaling
    if ensenso_json.has(node, f"{sm}/ScaledMinimumDisparity") and ensenso_json.has(
        node, f"{sm}/ScaledNumberOfDisparities"
    ):
        given_low = ensenso_json.number(node, f"{sm}/ScaledMinimumDisparity", where)
        given_count = ensenso_json.number(node, f"{sm}/ScaledNumberOfDisparities", where)
        if abs(given_low - min_d * scaling) <= 2 and abs(given_count - num_d * scaling) <= 2 and given_count > 0:
            low, count = given_low, given_count
    return int(low), max(16, int(np.ceil(count / 16.0)) * 16)
