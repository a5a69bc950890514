"""Camera models: pinhole and telecentric, each with ``project`` and ``lift``.

Frames and units everywhere in binpick: the camera frame is OpenCV's (x right, y down,
z forward along the view axis), metres. Pixel coordinates ``(u, v)`` are (column, row) floats with
the centre of pixel ``[0, 0]`` at ``(0.0, 0.0)``; arrays are indexed ``[row, col]``.

"Depth" is always the z coordinate in the camera frame (not the range along the ray).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from store.errors import ConfigError


def _check_positive(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0:
        raise ConfigError(f"camera: {name} must be a positive finite number, got {value!r}")


def _check_size(width: int, height: int) -> None:
    if int(width) != width or int(height) != height or width <= 0 or height <= 0:
        raise ConfigError(f"camera: width and height must be positive integers, got {width}x{height}")


def _last_axis(name: str, array: np.ndarray, size: int) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.shape[-1:] != (size,):
        raise ValueError(f"{name}: expected shape (..., {size}), got {array.shape}")
    return array


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole model with intrinsics in pixels for an image of ``width`` x ``height``.

    No distortion: images handed to binpick are already undistorted (and rectified for stereo).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: ClassVar[Literal["pinhole"]] = "pinhole"

    def __post_init__(self) -> None:
        _check_size(self.width, self.height)
        for name in ("fx", "fy"):
            _check_positive(name, getattr(self, name))
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ConfigError(f"camera: {name} must be finite, got {getattr(self, name)!r}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project camera-frame points.

        points: (..., 3) metres, camera frame, z > 0  ->  uv: (..., 2) pixels.
        """
        p = _last_axis("points", points, 3)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], axis=-1)

    def lift(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Lift pixels with their depth to camera-frame points.

        uv: (..., 2) pixels; depth: (...) metres along z  ->  points: (..., 3) metres.
        """
        uv = _last_axis("uv", uv, 2)
        z = np.asarray(depth, dtype=np.float64)
        x = (uv[..., 0] - self.cx) / self.fx * z
        y = (uv[..., 1] - self.cy) / self.fy * z
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1)

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Viewing rays through pixels.

        uv: (..., 2)  ->  (origins (..., 3), unit directions (..., 3)), camera frame.
        """
        d = self.lift(uv, np.ones(np.shape(uv)[:-1]))
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return np.zeros_like(d), d

    def pixel_size_at(self, depth: np.ndarray) -> np.ndarray:
        """Metres per pixel (horizontal) at the given depth: (...) -> (...)."""
        return np.asarray(depth, dtype=np.float64) / self.fx

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, **asdict(self)}


@dataclass(frozen=True)
class TelecentricCamera:
    """Orthographic (telecentric) model: every pixel is a fixed ``pixel_size_m`` step in x and y.

    Pixel ``(cx, cy)`` looks along the camera z axis through x = y = 0. Used for Ensenso's
    ``RenderPointMap`` (a top view of the bin) once its world frame is expressed as a camera frame
    through ``Scene.T_world_camera``.
    """

    width: int
    height: int
    pixel_size_m: float
    cx: float = 0.0
    cy: float = 0.0
    model: ClassVar[Literal["telecentric"]] = "telecentric"

    def __post_init__(self) -> None:
        _check_size(self.width, self.height)
        _check_positive("pixel_size_m", self.pixel_size_m)
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ConfigError(f"camera: {name} must be finite, got {getattr(self, name)!r}")

    def project(self, points: np.ndarray) -> np.ndarray:
        """points: (..., 3) metres, camera frame  ->  uv: (..., 2) pixels (z is ignored)."""
        p = _last_axis("points", points, 3)
        return np.stack([p[..., 0] / self.pixel_size_m + self.cx, p[..., 1] / self.pixel_size_m + self.cy], axis=-1)

    def lift(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """uv: (..., 2) pixels; depth: (...) metres along z  ->  points: (..., 3) metres."""
        uv = _last_axis("uv", uv, 2)
        z = np.asarray(depth, dtype=np.float64)
        x = (uv[..., 0] - self.cx) * self.pixel_size_m
        y = (uv[..., 1] - self.cy) * self.pixel_size_m
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1)

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """uv: (..., 2)  ->  (origins (..., 3) on z = 0, unit directions (..., 3) = +z)."""
        origins = self.lift(uv, np.zeros(np.shape(uv)[:-1]))
        directions = np.zeros_like(origins)
        directions[..., 2] = 1.0
        return origins, directions

    def pixel_size_at(self, depth: np.ndarray) -> np.ndarray:
        """Metres per pixel, the same at every depth: (...) -> (...)."""
        return np.full(np.shape(depth), self.pixel_size_m)

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, **asdict(self)}


Camera = PinholeCamera | TelecentricCamera


def camera_from_dict(data: dict[str, Any]) -> Camera:
    """Inverse of ``Camera.to_dict``; raises :class:`ConfigError` naming a missing or bad key."""
    model = data.get("model")
    cls: type[PinholeCamera] | type[TelecentricCamera]
    if model == "pinhole":
        cls = PinholeCamera
        keys = ("width", "height", "fx", "fy", "cx", "cy")
    elif model == "telecentric":
        cls = TelecentricCamera
        keys = ("width", "height", "pixel_size_m", "cx", "cy")
    else:
        raise ConfigError(f"camera: model must be 'pinhole' or 'telecentric', got {model!r}")
    missing = [k for k in keys if k not in data]
    if missing:
        raise ConfigError(f"camera: {model} camera is missing {', '.join(missing)}")
    values: dict[str, Any] = {k: float(data[k]) for k in keys}
    values["width"], values["height"] = int(data["width"]), int(data["height"])
    return cls(**values)


def pixel_grid(width: int, height: int) -> np.ndarray:
    """(H, W, 2) float64 pixel coordinates (u, v) of every pixel centre."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([u, v], axis=-1)
