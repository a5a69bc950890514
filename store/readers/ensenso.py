"""Ensenso file camera (``.zip``, ``.enscam`` or folder) -> one Scene per capture.

NxLib cannot run here, so depth is rebuilt as NxLib would: undistort and rectify both raw
images with the camera JSON's calibration (``cv2.initUndistortRectifyMap`` / ``remap``), match
them with OpenCV's semi-global matcher at the JSON's ``Parameters/DisparityMap/Scaling`` (0.5
on an N35, as the camera itself does) over its disparity range
(``StereoMatching/MinimumDisparity``, ``NumberOfDisparities``), upsample the disparity to full
resolution and reproject it with the JSON's ``Q`` (``Calibration/Stereo/Reprojection``).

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
#: the most memory stereo matching may take for its cost volume (the real N35 capture needs 0.16 GiB)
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
            if (self.path / name).stat().st_size > limit:
                raise SceneFormatError(f"{self.path / name}: {(self.path / name).stat().st_size:,} bytes, too large")
            return common.read_bytes(self.path / name)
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
    cost_volume = round(width * scaling) * round(height * scaling) * num_d * scaling * 2  # SGBM's int16 costs
    if cost_volume > MAX_COST_VOLUME_BYTES:
        raise SceneFormatError(
            f"{where}: stereo matching {width}x{height} at Scaling {scaling:g} over {num_d:g} disparities needs "
            f"{cost_volume / 2**30:.1f} GiB, more than binpick allows ({MAX_COST_VOLUME_BYTES / 2**30:.0f} GiB)"
        )
    pp = f"{dm}/PostProcessing"

    def optional(key: str, default: float, limit: float = 1e6) -> float:
        value = ensenso_json.number(node, key, where) if ensenso_json.has(node, key) else default
        if not 0 <= value <= limit:
            raise SceneFormatError(f"{where}: {key} must be in 0..{limit:g}, got {value:g}")
        return value

    return StereoCalibration(
        size=(width, height),
        K=K, D=D, R=R, P=P, Q=Q,  # type: ignore[arg-type]
        scaling=scaling,
        min_disparity=int(np.floor(min_d * scaling)),
        num_disparities=max(16, int(np.ceil(num_d * scaling / 16.0)) * 16),
        uniqueness_ratio=int(optional(f"{pp}/UniquenessRatio", 10, 100)),
        speckle_window=int(optional(f"{pp}/SpeckleRemoval/RegionSize", 150)),
        speckle_range=int(optional(f"{pp}/SpeckleRemoval/ComponentThreshold", 2)),
        median_radius=int(optional(f"{pp}/MedianFilterRadius", 0)),
    )  # fmt: skip


def _scaled(P: np.ndarray, s: float) -> np.ndarray:
    """Camera matrix for an image scaled by ``s`` (pixel centres map as (x + 0.5) * s - 0.5)."""
    Ps = P.copy()
    Ps[:2] *= s
    Ps[0, 2] = (P[0, 2] + 0.5) * s - 0.5
    Ps[1, 2] = (P[1, 2] + 0.5) * s - 0.5
    return Ps


_MAPS: dict[str, tuple[tuple[np.ndarray, np.ndarray], ...]] = {}


def rectification_maps(calib: StereoCalibration) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(left full, left scaled, right scaled) fixed-point remap maps, cached per calibration."""
    key = calib.key()
    if key not in _MAPS:
        w, h = calib.size
        s = calib.scaling
        small = (round(w * s), round(h * s))

        def maps(i: int, P: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
            return cv2.initUndistortRectifyMap(calib.K[i], calib.D[i], calib.R[i], P, size, cv2.CV_16SC2)

        left_full = maps(0, calib.P[0], (w, h))
        left_small = left_full if s == 1.0 else maps(0, _scaled(calib.P[0], s), small)
        right_small = maps(1, _scaled(calib.P[1], s), small)
        if len(_MAPS) > 8:
            _MAPS.clear()
        _MAPS[key] = (left_full, left_small, right_small)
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


def disparity(left: np.ndarray, right: np.ndarray, calib: StereoCalibration) -> tuple[np.ndarray, np.ndarray]:
    """SGBM on rectified (scaled) images -> (disparity float32 full-res pixels, valid bool), scaled size."""
    block = 5
    matcher = cv2.StereoSGBM.create(
        minDisparity=calib.min_disparity,
        numDisparities=calib.num_disparities,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        disp12MaxDiff=1,
        preFilterCap=63,
        uniquenessRatio=calib.uniqueness_ratio,
        speckleWindowSize=calib.speckle_window,
        speckleRange=calib.speckle_range,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )
    raw = matcher.compute(left, right)
    lo, hi = calib.min_disparity * 16, (calib.min_disparity + calib.num_disparities - 1) * 16
    valid = (raw > lo) & (raw < hi)  # the range's ends are where failed matches pile up
    if calib.median_radius > 0:
        raw = cv2.medianBlur(raw, 2 * min(calib.median_radius, 2) + 1)
        valid &= (raw > lo) & (raw < hi)
    return raw.astype(np.float32) / (16.0 * calib.scaling), valid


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


def _reconstruct(path: Path, capture: CaptureFiles, members: _Members, options: ReadOptions, multi: bool) -> Scene:
    calib_raw = members.read(capture.calib, limit=ensenso_json.MAX_JSON_BYTES)
    where = f"{path}: {capture.calib}" if members.archive is not None or path.is_dir() else str(path)
    node = ensenso_json.parse_json(calib_raw, where)
    calib = parse_calibration(node, where)
    left_raw, right_raw = members.read(capture.left), members.read(capture.right)
    left = _decode_grey(left_raw, capture.left, path, calib.size)
    right = _decode_grey(right_raw, capture.right, path, calib.size)
    left_full_map, left_map, right_map = rectification_maps(calib)
    left_rect = cv2.remap(left, *left_full_map, cv2.INTER_LINEAR)
    if left_map is left_full_map:
        left_small = left_rect
    else:
        left_small = cv2.remap(left, *left_map, cv2.INTER_LINEAR)
    right_small = cv2.remap(right, *right_map, cv2.INTER_LINEAR)
    disp, valid = disparity(left_small, right_small, calib)
    disp, valid = _upsample(disp, valid, calib.size, calib.scaling)
    depth, valid = reproject(disp, valid, calib.Q)
    P = calib.P[0]
    camera = PinholeCamera(calib.size[0], calib.size[1], *(float(P[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2))))
    T = ensenso_json.link_to_matrix(node, where) if options.apply_link else None
    if options.apply_link and T is None:
        raise SceneFormatError(f"{where}: --apply-link given, but the camera JSON has no Link")
    source = SceneSource(
        path, FORMAT, common.sha256_bytes(left_raw, right_raw, calib_raw), capture.base if multi else None
    )
    return common.scene_from_depth(depth, camera, source, T, left_rect, path)
