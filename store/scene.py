"""The ``Scene``: one depth capture with its camera, as every reader returns it.

Frames and units: see :mod:`store.camera`. ``T_world_camera`` is the (4, 4) pose of the camera in
the world (or workspace) frame; the identity when the file gives no link.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from store.camera import Camera, pixel_grid


@dataclass(frozen=True)
class SceneSource:
    """Where a scene came from.

    path: the file or folder read; format: reader name (e.g. ``"ensenso-filecamera"``,
    ``"pointmap-tiff"``, ``"telecentric-tiff"``, ``"depth-png"``, ``"pcd"``, ``"ply"``,
    ``"synthetic"``); content_hash: sha256 hex of the bytes the scene was built from (for an archive
    with several captures, of that capture's files); capture: the capture's base name inside a
    multi-capture source, else ``None``.
    """

    path: Path
    format: str
    content_hash: str
    capture: str | None = None

    @property
    def scene_id(self) -> str:
        """Stable identity: the content hash (16 hex) plus the capture name for multi-capture files."""
        head = self.content_hash[:16]
        return f"{head}:{self.capture}" if self.capture else head


@dataclass(frozen=True, eq=False)
class Scene:
    """One depth image with everything needed to lift it to 3D.

    depth: (H, W) float32, metres along the camera z axis; 0.0 wherever ``valid`` is False.
    valid: (H, W) bool, True where depth was measured.
    camera: the camera model of the depth image (its width and height are W and H).
    source: provenance and content hash.
    T_world_camera: (4, 4) float64 pose of the camera in the world frame.
    intensity: optional (H, W) uint8 grey or (H, W, 3) uint8 RGB image registered to ``depth``.
    points: optional (H, W, 3) float32 camera-frame point map in metres, NaN where invalid; when
        absent :meth:`point_map` lifts ``depth`` through ``camera``.
    """

    depth: np.ndarray
    valid: np.ndarray
    camera: Camera
    source: SceneSource
    T_world_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    intensity: np.ndarray | None = None
    points: np.ndarray | None = None

    def __post_init__(self) -> None:
        h, w = self.depth.shape if self.depth.ndim == 2 else (None, None)
        if self.depth.ndim != 2 or self.depth.dtype != np.float32:
            raise ValueError(f"depth: expected (H, W) float32, got {self.depth.shape} {self.depth.dtype}")
        if self.valid.shape != self.depth.shape or self.valid.dtype != np.bool_:
            raise ValueError(f"valid: expected ({h}, {w}) bool, got {self.valid.shape} {self.valid.dtype}")
        if (self.camera.width, self.camera.height) != (w, h):
            raise ValueError(f"camera: size {self.camera.width}x{self.camera.height} does not match depth {w}x{h}")
        if np.shape(self.T_world_camera) != (4, 4):
            raise ValueError(f"T_world_camera: expected (4, 4), got {np.shape(self.T_world_camera)}")
        if self.intensity is not None and self.intensity.shape[:2] != (h, w):
            raise ValueError(f"intensity: expected ({h}, {w}[, 3]), got {self.intensity.shape}")
        if self.points is not None and self.points.shape != (h, w, 3):
            raise ValueError(f"points: expected ({h}, {w}, 3), got {self.points.shape}")

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])

    @property
    def scene_id(self) -> str:
        """Stable identity: ``SceneSource.scene_id`` of where the scene came from."""
        return self.source.scene_id

    @property
    def valid_fraction(self) -> float:
        return float(self.valid.mean())

    def point_map(self) -> np.ndarray:
        """(H, W, 3) float32 camera-frame points in metres, NaN where invalid."""
        if self.points is not None:
            return self.points
        pts = self.camera.lift(pixel_grid(self.width, self.height), self.depth).astype(np.float32)
        pts[~self.valid] = np.nan
        return pts

    def valid_points(self) -> np.ndarray:
        """(N, 3) float32 camera-frame points of the valid pixels, in row-major pixel order."""
        return self.point_map()[self.valid]


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def sha256_arrays(*arrays: np.ndarray) -> str:
    """Hex sha256 over the shapes, dtypes and bytes of arrays (for scenes made in memory)."""
    digest = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        digest.update(f"{a.shape}{a.dtype.str}".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()
