"""Ensenso file camera (``.zip``, ``.enscam`` or folder) -> one Scene per capture.

NxLib cannot run here, so depth is rebuilt as NxLib would: undistort and rectify both raw
images with the camera JSON's calibration (``cv2.initUndistortRectifyMap`` / ``remap``), match
them with OpenCV's semi-global matcher at the JSON's ``Parameters/DisparityMap/Scaling`` (0.5
on an N35, as the camera itself does) over its disparity range
(``StereoMatching/ScaledMinimumDisparity``, ``ScaledNumberOfDisparities``; else
``MinimumDisparity``, ``NumberOfDisparities`` times Scaling), upsample the disparity to full
resolution and reproject it with the JSON's ``Q`` (``Calibration/Stereo/Reprojection``).

**Padding** (``StereoMatching/Padding``, default true): both images are rectified onto canvases
wider than the image, so every column is matched over the whole disparity range, whether it is
negative, positive or straddles zero (:func:`canvas`); without it OpenCV leaves the first
``MinimumDisparity + NumberOfDisparities`` and the last ``-MinimumDisparity`` columns empty (the
whole right bin of the shared N35 capture). Matches that fall where the other camera's sensor saw
nothing are dropped.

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

The Scene is in the **left rectified camera frame** (metres; pinhole camera =
``Calibration/Stereo/Left/Camera``), with the rectified left image as intensity.
``ReadOptions.apply_link`` sets ``T_world_camera`` from the JSON's ``Link`` (camera -> link target).
``ReadOptions.camera`` and ``depth_scale_m`` do not apply: the file camera's calibration always wins.

A capture is ``<base>_left.png`` + ``<base>_right.png`` + ``<base>_calib.json``; flex-view
captures (``<base>_NN_left.png``) use their first image pair. Captures are ordered by base name.
"""

from __future__ import annotations

import hashlib
import re
import zipfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import cv2
import numpy as np

from store.camera import PinholeCamera
from store.errors import SceneFormatError
from store.readers import common, ensenso_json
from store.readers.options import ReadOptions
from store.readers.png import png_header
from store.scene import Scene, SceneSource

FORMAT = "ensenso-filecamera"
#: largest archive member binpick inflates (a raw 1280x1024 PNG is about 0.6 MB)
MAX_MEMBER_BYTES = 256 * 1024 * 1024
#: the most bytes read out of one archive in all (members add up: a real N35 capture holds 1.3 MB)
MAX_ARCHIVE_BYTES = 256 * 1024 * 1024
#: the most memory stereo matching may take for its cost volume (the real N35 capture needs 0.22 GiB)
MAX_COST_VOLUME_BYTES = 2 * 2**30
_CALIB = re.compile(r"^(?P<base>.+)_calib\.json$")


@dataclass(frozen=True)
class CaptureFiles:
    """Member names (archive) or file names (folder) of one capture."""

    base: str
    left: str
    right: str
    calib: str


def captures_in(names: Iterable[str]) -> list[CaptureFiles]:
    """The stereo captures among file names (paths inside an archive or folder), by base name."""
    names = set(names)
    found = []
    for name in sorted(names):
        match = _CALIB.match(PurePosixPath(name).name)
        if not match:
            continue
        stem = name[: -len("_calib.json")]
        for left, right in ((f"{stem}_left.png", f"{stem}_right.png"), (f"{stem}_00_left.png", f"{stem}_00_right.png")):
            if left in names and right in names:
                found.append(CaptureFiles(match["base"], left, right, name))
                break
    return found


def is_file_camera_folder(path: Path) -> bool:
    """True when ``path`` is a folder holding at least one stereo capture (not searched deeper)."""
    try:
        return path.is_dir() and bool(captures_in(p.name for p in path.iterdir() if p.is_file()))
    except OSError:
        return False


def capture_names(path: Path) -> list[str]:
    """Base names of the stereo captures of a file camera, in the order :func:`read` returns them."""
    members = _Members(path)
    try:
        return [c.base for c in captures_in(members.names)]
    finally:
        if members.archive is not None:
            members.archive.close()


def read(path: Path, options: ReadOptions) -> list[Scene]:
    """Every selected capture of a file camera, reconstructed (see the module docstring)."""
    members = _Members(path)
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


class _Members:
    """Uniform byte access to the files of a zip/.enscam archive or a folder."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.archive: zipfile.ZipFile | None = None
        self.read_total = 0  # bytes read out of the archive so far (see MAX_ARCHIVE_BYTES)
        if path.is_dir():
            self.names = [p.name for p in path.iterdir() if p.is_file()]
            return
        try:
            self.archive = zipfile.ZipFile(path)
            infos = self.archive.infolist()
        except FileNotFoundError:
            raise SceneFormatError(f"{path}: no such file") from None
        except (zipfile.BadZipFile, OSError, EOFError) as error:
            raise SceneFormatError(f"{path}: not a readable zip archive ({error})") from None
        self.sizes = {info.filename: info.file_size for info in infos}
        self.names = [info.filename for info in infos if not info.is_dir()]

    def read(self, name: str, limit: int = MAX_MEMBER_BYTES) -> bytes:
        """The bytes of member ``name``, refused (before reading) above ``limit`` bytes."""
        if self.archive is None:
            return common.read_bytes(self.path / name, limit)
        if self.sizes[name] > limit:
            raise SceneFormatError(f"{self.path}: member {name} claims {self.sizes[name]:,} bytes, too large")
        self.read_total += self.sizes[name]
        if self.read_total > MAX_ARCHIVE_BYTES:
            raise SceneFormatError(
                f"{self.path}: its members add up to more than the {MAX_ARCHIVE_BYTES:,} bytes binpick reads"
                f" from one archive (at {name})"
            )
        try:
            return self.archive.read(name)
        except RuntimeError as error:  # zipfile's "File ... is encrypted, password required for extraction"
            raise SceneFormatError(f"{self.path}: member {name} cannot be read ({error})") from None
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, NotImplementedError) as error:
            raise SceneFormatError(f"{self.path}: member {name} is truncated or corrupt ({error})") from None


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


def _decode_grey(raw: bytes, name: str, path: Path, size: tuple[int, int]) -> np.ndarray:
    header = png_header(raw)
    if header is None:
        raise SceneFormatError(f"{path}: {name} is not a PNG file")
    if (header[0], header[1]) != size:
        raise SceneFormatError(f"{path}: {name} is {header[0]}x{header[1]}, the camera JSON says {size[0]}x{size[1]}")
    common.check_png_chunks(raw, f"{path}: {name}")
    decoded, said = common.decode_image(raw)
    if decoded is None:
        raise SceneFormatError(f"{path}: {name} is not a readable PNG{common.because(said)}")
    image = np.asarray(decoded)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if image.dtype == np.uint16:
        image = (image // 256).astype(np.uint8)
    if image.dtype != np.uint8:
        raise SceneFormatError(f"{path}: {name} must be an 8-bit grey image, got {image.dtype}")
    if (image.shape[1], image.shape[0]) != size:
        raise SceneFormatError(
            f"{path}: {name} is {image.shape[1]}x{image.shape[0]}, the camera JSON says {size[0]}x{size[1]}"
        )
    return image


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


def _reconstruct(path: Path, capture: CaptureFiles, members: _Members, options: ReadOptions, multi: bool) -> Scene:
    calib_raw = members.read(capture.calib, limit=ensenso_json.MAX_JSON_BYTES)
    where = f"{path}: {capture.calib}" if members.archive is not None or path.is_dir() else str(path)
    node = ensenso_json.parse_json(calib_raw, where)
    calib = parse_calibration(node, where)
    left_raw, right_raw = members.read(capture.left), members.read(capture.right)
    left = _decode_grey(left_raw, capture.left, path, calib.size)
    right = _decode_grey(right_raw, capture.right, path, calib.size)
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
