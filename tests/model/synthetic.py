"""Synthetic depth scenes for the model tests: a plane with boxes and holes, made in memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from store.camera import Camera, PinholeCamera
from store.scene import Scene, SceneSource, sha256_arrays


def camera(width: int = 640, height: int = 480, f: float = 600.0) -> PinholeCamera:
    return PinholeCamera(width, height, f, f, (width - 1) / 2, (height - 1) / 2)


def scene_from_depth(depth: np.ndarray, cam: Camera, valid: np.ndarray | None = None) -> Scene:
    """A Scene from a depth array (metres); ``valid`` defaults to depth > 0."""
    depth = np.asarray(depth, dtype=np.float32)
    valid = depth > 0 if valid is None else valid
    depth = np.where(valid, depth, 0).astype(np.float32)
    source = SceneSource(Path("synthetic"), "synthetic", sha256_arrays(depth, valid))
    return Scene(depth=depth, valid=valid, camera=cam, source=source)


def boxes_scene(
    boxes: list[tuple[int, int, int, int, float]],
    holes: list[tuple[int, int, int, int]] = (),  # type: ignore[assignment]
    plane_z: float = 0.6,
    cam: Camera | None = None,
) -> Scene:
    """A plane at ``plane_z`` with boxes ``(u0, v0, u1, v1, height_m)`` (pixel spans, end
    exclusive) standing on it, and holes ``(u0, v0, u1, v1)`` of missing depth."""
    cam = cam or camera()
    depth = np.full((cam.height, cam.width), plane_z, np.float32)
    for u0, v0, u1, v1, h in boxes:
        depth[v0:v1, u0:u1] = plane_z - h
    valid = np.ones(depth.shape, bool)
    for u0, v0, u1, v1 in holes:
        valid[v0:v1, u0:u1] = False
    return scene_from_depth(depth, cam, valid)
