"""The Ensenso camera node as JSON (``*_calib.json``): typed access with clear errors.

Every matrix in the file is column-major (each inner list is one column): ``np.array(v).T`` is the
usual row-major matrix. Lengths in the file are millimetres; what leaves this module is metres.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from store.errors import SceneFormatError


def parse_json(raw: bytes, where: Path | str) -> dict[str, Any]:
    """Parse JSON bytes into a dict, or raise :class:`SceneFormatError` naming ``where``."""
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise SceneFormatError(f"{where}: not valid JSON ({error})") from None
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


def matrix(node: dict[str, Any], key: str, shape: tuple[int, int], where: Path | str) -> np.ndarray:
    """A column-major matrix from the file as a row-major float64 array of ``shape``."""
    value = get(node, key, where)
    try:
        array = np.asarray(value, dtype=np.float64).T
    except (TypeError, ValueError):
        raise SceneFormatError(f"{where}: {key} is not a numeric matrix") from None
    if array.shape != shape or not np.isfinite(array).all():
        raise SceneFormatError(f"{where}: {key} must be a finite {shape[0]}x{shape[1]} matrix, got shape {array.shape}")
    return array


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
    try:
        vector = np.asarray(value, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise SceneFormatError(f"{where}: {key} is not numeric") from None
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
    axis = np.asarray(get(node, "Link/Rotation/Axis", where) if angle else [0.0, 0.0, 1.0], dtype=np.float64)
    translation = np.asarray(get(node, "Link/Translation", where) if has(node, "Link/Translation") else [0, 0, 0])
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
