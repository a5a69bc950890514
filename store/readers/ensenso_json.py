"""The Ensenso camera node as JSON (``*_calib.json``): typed access with clear errors.

Every matrix in the file is column-major (each inner list is one column): ``np.array(v).T`` is the
usual row-major matrix. Lengths in the file are millimetres; what leaves this module is metres.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from store import jsonio
from store.errors import SceneFormatError

#: the largest JSON file (camera node, sidecar) parsed: a real Ensenso camera JSON is ~10 kB.
MAX_JSON_BYTES = 16 * 1024 * 1024


def parse_json(raw: bytes, where: Path | str) -> dict[str, Any]:
    """Parse JSON bytes into a dict, or raise :class:`SceneFormatError` naming ``where``."""
    if len(raw) > MAX_JSON_BYTES:
        raise SceneFormatError(f"{where}: {len(raw):,} bytes of JSON, more than the {MAX_JSON_BYTES:,} binpick parses")
    data = jsonio.parse_json(raw, f"{where}: not valid JSON", SceneFormatError)
    if not isinstance(data, dict):
        raise SceneFormatError(f"{where}: expected a JSON object at the top level")
    return data


def get(node: dict[str, Any], key: str, where: Path | str) -> Any:
    """Value at the slash-separated ``key`` (e.g. ``"Calibration/Stereo/Baseline"``)."""
    value: Any = node
    for part in key.split("/"):
        if not isinstance(value, dict) or part not in value or value[part] is None:
            raise SceneFormatError(f"{where}: camera JSON is missing the key {key}")
        value = value[part]
    return value


def has(node: dict[str, Any], key: str) -> bool:
    value: Any = node
    for part in key.split("/"):
        if not isinstance(value, dict) or value.get(part) is None:
            return False
        value = value[part]
    return True


def numeric_array(value: Any, key: str, where: Path | str) -> np.ndarray:
    """``value`` (a number or nested lists of numbers, rectangular) as a float64 array.

    Strings, booleans, nulls and ragged lists are refused naming ``key`` (NumPy alone would turn
    ``"1.5"`` into 1.5 and a ragged list into an object array).
    """
    try:
        cells = np.asarray(value, dtype=object)
    except ValueError:
        raise SceneFormatError(f"{where}: {key} is a ragged array, expected a rectangular one") from None
    flat = cells.ravel().tolist()
    if any(isinstance(v, list) for v in flat):  # NumPy keeps the rows of a ragged list as objects
        raise SceneFormatError(f"{where}: {key} is a ragged array, expected a rectangular one")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in flat):  # a few dozen cells
        bad = next(v for v in flat if not isinstance(v, int | float) or isinstance(v, bool))
        raise SceneFormatError(f"{where}: {key} must hold numbers only, found {bad!r}")
    return np.asarray(flat, dtype=np.float64).reshape(cells.shape)


def matrix(node: dict[str, Any], key: str, shape: tuple[int, int], where: Path | str) -> np.ndarray:
    """A column-major matrix from the file as a row-major float64 array of ``shape``."""
    array = numeric_array(get(node, key, where), key, where).T
    if array.shape != shape or not np.isfinite(array).all():
        raise SceneFormatError(f"{where}: {key} must be a finite {shape[0]}x{shape[1]} matrix, got shape {array.shape}")
    return array


def image_size(node: dict[str, Any], key: str, where: Path | str) -> tuple[int, int]:
    """``[width, height]`` at ``key``: two positive integers (not strings, not booleans)."""
    value = get(node, key, where)
    if not (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    ):
        raise SceneFormatError(f"{where}: {key} must be [width, height] in pixels, got {value!r}")
    return int(value[0]), int(value[1])


def camera_matrix(node: dict[str, Any], key: str, where: Path | str) -> np.ndarray:
    """A 3x3 pinhole camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``: positive focal lengths, invertible."""
    K = matrix(node, key, (3, 3), where)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise SceneFormatError(f"{where}: {key} needs positive focal lengths, got fx={K[0, 0]:g}, fy={K[1, 1]:g}")
    if K[2, 2] == 0 or abs(np.linalg.det(K)) < 1e-12 * K[0, 0] * K[1, 1] * abs(K[2, 2]):
        raise SceneFormatError(f"{where}: {key} is a singular camera matrix (its last row must be [0, 0, 1])")
    return K


def column_major(array: np.ndarray) -> list[list[float]]:
    """Row-major matrix -> the file's column-major nested list."""
    return np.asarray(array, dtype=np.float64).T.tolist()


def number(node: dict[str, Any], key: str, where: Path | str) -> float:
    value = get(node, key, where)
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise SceneFormatError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def distortion(node: dict[str, Any], key: str, where: Path | str) -> np.ndarray:
    """OpenCV distortion vector ``[k1, k2, p1, p2, k3]`` from either file layout.

    Older files store that 5-list directly; newer ones a dict ``{K1, K2, K3, T1, T2, Rx, Ry}``
    (``Rx``/``Ry``, a sensor tilt of about 1e-3, is ignored as by the official ROS driver).
    """
    value = get(node, key, where)
    if isinstance(value, dict):
        missing = [k for k in ("K1", "K2", "K3", "T1", "T2") if k not in value]
        if missing:
            raise SceneFormatError(f"{where}: {key} is missing {', '.join(missing)}")
        value = [value["K1"], value["K2"], value["T1"], value["T2"], value["K3"]]
    vector = numeric_array(value, key, where).ravel()
    if vector.size not in (4, 5, 8, 12, 14) or not np.isfinite(vector).all():
        raise SceneFormatError(f"{where}: {key} must hold 4, 5, 8, 12 or 14 finite coefficients, got {vector.size}")
    return vector


def link_to_matrix(node: dict[str, Any], where: Path | str) -> np.ndarray | None:
    """(4, 4) float64 ``T_target_camera`` in metres from ``Link``, or ``None`` when there is none.

    ``Link`` = ``{Rotation: {Angle (rad), Axis[3]}, Translation[3] (mm), Target}`` maps camera
    coordinates to the link target's: ``p_target = R @ p_camera + t``.
    """
    if not has(node, "Link/Rotation") and not has(node, "Link/Translation"):
        return None
    angle = number(node, "Link/Rotation/Angle", where) if has(node, "Link/Rotation") else 0.0
    axis = numeric_array(
        get(node, "Link/Rotation/Axis", where) if angle else [0.0, 0.0, 1.0], "Link/Rotation/Axis", where
    )
    translation = numeric_array(
        get(node, "Link/Translation", where) if has(node, "Link/Translation") else [0, 0, 0], "Link/Translation", where
    )
    if axis.shape != (3,) or translation.shape != (3,) or not np.isfinite(np.r_[axis, translation]).all():
        raise SceneFormatError(f"{where}: Link needs a 3-vector Rotation/Axis and Translation")
    norm = np.linalg.norm(axis)
    if angle and norm == 0:
        raise SceneFormatError(f"{where}: Link/Rotation/Axis is the zero vector")
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(axis / (norm or 1.0) * angle)[0]
    T[:3, 3] = translation.astype(np.float64) / 1000.0
    return T


def matrix_to_link(T: np.ndarray, target: str) -> dict[str, Any]:
    """Inverse of :func:`link_to_matrix` (``T``: (4, 4) metres)."""
    rvec = cv2.Rodrigues(np.asarray(T, dtype=np.float64)[:3, :3])[0].ravel()
    angle = float(np.linalg.norm(rvec))
    axis = (rvec / angle).tolist() if angle > 0 else [0.0, 0.0, 1.0]
    return {
        "Rotation": {"Angle": angle, "Axis": axis},
        "Translation": (np.asarray(T, dtype=np.float64)[:3, 3] * 1000.0).tolist(),
        "Target": target,
    }
