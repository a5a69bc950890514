"""Camera sidecar files: intrinsics, depth scale and pose written beside a depth image.

Accepted layouts (JSON, or YAML read through OpenCV's ``FileStorage``), first match wins:

- binpick's own (what :mod:`store.write` writes): ``Camera.to_dict()`` keys (``model``,
  ``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy`` or ``pixel_size_m``), optional
  ``depth_scale_m``, ``T_world_camera`` (4x4 row-major, metres) and ``depth_unit_m``;
- an Ensenso camera node (``Calibration/Stereo/Left/Camera``, column-major, + ``Sensor/Size``);
- ROS ``camera_info`` YAML (``camera_matrix: {data: [9]}``, ``image_width``, ``image_height``)
  or ROS 2 (``k: [9]``), a bare ``K`` (3x3 or 9), or ``fx``/``fy``/``cx``/``cy``.

Sidecar names tried beside ``<dir>/<stem>.<ext>``: ``<stem>.json|yaml|yml``,
``<stem>_intrinsics.*``, ``<stem>_camera.*``, ``<stem>_calib.json``, then ``intrinsics.*``,
``camera_info.*`` and ``camera.*`` in the same folder.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from store import camera as cam
from store.errors import ConfigError, SceneFormatError
from store.readers import common, ensenso_json

SIDECAR_EXTENSIONS = (".json", ".yaml", ".yml")
_STEM_SUFFIXES = ("", "_intrinsics", "_camera", "_calib")
_FOLDER_NAMES = ("intrinsics", "camera_info", "camera")


@dataclass(frozen=True)
class Intrinsics:
    """A camera model without (or with) an image size; ``camera(w, h)`` fixes the size."""

    model: str
    fx: float = math.nan
    fy: float = math.nan
    cx: float = 0.0
    cy: float = 0.0
    pixel_size_m: float = math.nan
    width: int | None = None
    height: int | None = None
    #: the sidecar file these intrinsics came from (None: the command line), named in errors
    where: str | None = None

    @classmethod
    def of(cls, camera: cam.Camera) -> Intrinsics:
        if isinstance(camera, cam.PinholeCamera):
            return cls("pinhole", camera.fx, camera.fy, camera.cx, camera.cy, width=camera.width, height=camera.height)
        return cls("telecentric", cx=camera.cx, cy=camera.cy, pixel_size_m=camera.pixel_size_m,
                   width=camera.width, height=camera.height)  # fmt: skip

    def camera(self, width: int, height: int) -> cam.Camera:
        """The camera for an image of ``width`` x ``height``; a sidecar that states another size, or
        values no camera can have (focal lengths <= 0, ...), raise :class:`SceneFormatError` naming it."""
        if self.where is not None and self.width is not None and (self.width, self.height) != (width, height):
            raise SceneFormatError(
                f"{self.where}: says the image is {self.width}x{self.height}, but it is {width}x{height}"
            )
        try:
            if self.model == "pinhole":
                return cam.PinholeCamera(width, height, self.fx, self.fy, self.cx, self.cy)
            return cam.TelecentricCamera(width, height, self.pixel_size_m, self.cx, self.cy)
        except ConfigError as error:
            raise SceneFormatError(f"{self.where or 'the camera flags'}: {error}") from None


@dataclass(frozen=True)
class Sidecar:
    """What a sidecar file says; ``raw`` is its bytes (part of the scene's content hash)."""

    path: Path
    raw: bytes
    intrinsics: Intrinsics | None
    depth_scale_m: float | None
    T_world_camera: np.ndarray | None
    data: dict[str, Any]


def candidates(path: Path) -> list[Path]:
    """Sidecar paths to try for a scene file, most specific first."""
    names = [f"{path.stem}{suffix}{ext}" for suffix in _STEM_SUFFIXES for ext in SIDECAR_EXTENSIONS]
    names += [f"{name}{ext}" for name in _FOLDER_NAMES for ext in SIDECAR_EXTENSIONS]
    return [path.with_name(name) for name in names]


def find(path: Path) -> Sidecar | None:
    """The first sidecar of ``path`` that exists, parsed; ``None`` when there is none."""
    for candidate in candidates(path):
        if candidate.is_file():
            return load(candidate)
    return None


def load(path: Path) -> Sidecar:
    """Parse one sidecar file (JSON or YAML) or raise :class:`SceneFormatError` naming it."""
    raw = common.read_bytes(path)
    data = ensenso_json.parse_json(raw, path) if path.suffix == ".json" else _parse_yaml(path)
    intrinsics = _intrinsics(data, path)
    if intrinsics is not None:
        intrinsics = replace(intrinsics, where=str(path))
    return Sidecar(path, raw, intrinsics, _depth_scale(data, path), _pose(data, path), data)


def _parse_yaml(path: Path) -> dict[str, Any]:
    try:
        with common.native_stderr() as said:
            storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
            ok = storage.isOpened()
    except (cv2.error, SystemError) as error:  # SystemError: OpenCV's parser raised inside the constructor
        inner = (error.__cause__ or error.__context__ or error) if isinstance(error, SystemError) else error
        where = str(getattr(inner, "func", "") or "")  # OpenCV puts "<file>(<line>): <problem>" there
        reason = re.sub(r"^\((\d+)\):", r"line \1:", where.rsplit(str(path), 1)[-1].strip())
        reason = reason or " ".join(str(inner).split()) or (said[-1] if said else "")
        raise SceneFormatError(f"{path}: not a readable YAML file ({reason})") from None
    if not ok:
        raise SceneFormatError(f"{path}: not a readable YAML file")
    try:
        data = _node_to_python(storage.root())
    except RecursionError:
        raise SceneFormatError(f"{path}: YAML nested too deeply") from None
    finally:
        storage.release()
    if not isinstance(data, dict):
        raise SceneFormatError(f"{path}: expected a mapping at the top level")
    return data


def _node_to_python(node: cv2.FileNode) -> Any:
    if node.isMap():
        return {key: _node_to_python(node.getNode(key)) for key in node.keys()}
    if node.isSeq():
        return [_node_to_python(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    mat = node.mat()  # an OpenCV "!!opencv-matrix"
    return None if mat is None else mat.tolist()


def _float(data: dict[str, Any], key: str, where: Path) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SceneFormatError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def _size(data: dict[str, Any], where: Path) -> tuple[int | None, int | None]:
    for wkey, hkey in (("width", "height"), ("image_width", "image_height")):
        if wkey in data and hkey in data:
            return int(_float(data, wkey, where)), int(_float(data, hkey, where))
    return None, None


def _finite_matrix(value: Any, n: int, where: Path, key: str, alternative: str = "") -> np.ndarray:
    """``value`` as a finite (n, n) float64 matrix; ``alternative`` extends the shape in the error."""
    try:
        matrix = ensenso_json.numeric_array(value, key, where).reshape(n, n)
    except ValueError:
        raise SceneFormatError(f"{where}: {key} must be a {n}x{n} matrix{alternative}") from None
    if not np.isfinite(matrix).all():
        raise SceneFormatError(f"{where}: {key} has non-finite entries")
    return matrix


def _K(value: Any, where: Path, key: str) -> np.ndarray:
    if isinstance(value, dict) and "data" in value:
        value = value["data"]
    return _finite_matrix(value, 3, where, key, " (or 9 numbers)")


def _intrinsics(data: dict[str, Any], where: Path) -> Intrinsics | None:
    width, height = _size(data, where)
    if "Calibration" in data:  # an Ensenso camera node: the rectified left camera
        K = ensenso_json.matrix(data, "Calibration/Stereo/Left/Camera", (3, 3), where)
        if ensenso_json.has(data, "Sensor/Size"):
            width, height = ensenso_json.image_size(data, "Sensor/Size", where)
        return Intrinsics("pinhole", K[0, 0], K[1, 1], K[0, 2], K[1, 2], width=width, height=height)
    model = data.get("model")
    if model == "telecentric" or ("pixel_size_m" in data and model is None):
        if "pixel_size_m" not in data:
            raise SceneFormatError(f"{where}: a telecentric camera needs pixel_size_m")
        cx = _float(data, "cx", where) if "cx" in data else 0.0
        cy = _float(data, "cy", where) if "cy" in data else 0.0
        return Intrinsics("telecentric", cx=cx, cy=cy, pixel_size_m=_float(data, "pixel_size_m", where),
                          width=width, height=height)  # fmt: skip
    if model not in (None, "pinhole"):
        raise SceneFormatError(f"{where}: model must be 'pinhole' or 'telecentric', got {model!r}")
    for key in ("K", "k", "camera_matrix", "intrinsic_matrix"):
        if key in data:
            K = _K(data[key], where, key)
            return Intrinsics("pinhole", K[0, 0], K[1, 1], K[0, 2], K[1, 2], width=width, height=height)
    keys = ("fx", "fy", "cx", "cy")
    present = [k for k in keys if k in data]
    if present:
        missing = [k for k in keys if k not in data]
        if missing:
            raise SceneFormatError(f"{where}: pinhole intrinsics are missing {', '.join(missing)}")
        fx, fy, cx, cy = (_float(data, k, where) for k in keys)
        return Intrinsics("pinhole", fx, fy, cx, cy, width=width, height=height)
    return None


def _depth_scale(data: dict[str, Any], where: Path) -> float | None:
    if "depth_scale_m" in data:
        scale = _float(data, "depth_scale_m", where)
    elif "depth_scale_mm" in data:
        scale = _float(data, "depth_scale_mm", where) / 1000.0
    else:
        return None
    if scale <= 0:
        raise SceneFormatError(f"{where}: depth scale must be positive, got {scale}")
    return scale


def _pose(data: dict[str, Any], where: Path) -> np.ndarray | None:
    value = data.get("T_world_camera")
    if value is None and isinstance(data.get("binpick"), dict):
        value = data["binpick"].get("T_world_camera")
    if value is None:
        return None
    return _finite_matrix(value, 4, where, "T_world_camera")
