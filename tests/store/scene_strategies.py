"""Hypothesis strategies for small random Scenes (shared by the writer round-trip tests)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from store.camera import PinholeCamera, TelecentricCamera
from store.readers.common import from_metres, to_metres
from store.scene import Scene, SceneSource, sha256_arrays


@st.composite
def rigid_poses(draw) -> np.ndarray:
    if draw(st.booleans()):
        return np.eye(4)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(draw(st.lists(st.floats(-3, 3), min_size=3, max_size=3))).as_matrix()
    T[:3, 3] = draw(st.lists(st.floats(-2, 2), min_size=3, max_size=3))
    return T


@st.composite
def scenes(draw, model: str = "pinhole", snap_mm: bool = True, colour: bool | None = None) -> Scene:
    """A random Scene: (2..10) x (2..10) px, depths 0.1..4 m, some pixels invalid."""
    h, w = draw(st.integers(2, 10)), draw(st.integers(2, 10))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if model == "pinhole":
        f = draw(st.floats(50, 3000))
        camera = PinholeCamera(
            w, h, f, f * draw(st.floats(0.9, 1.1)), draw(st.floats(-5, w + 5)), draw(st.floats(-5, h + 5))
        )
    else:
        camera = TelecentricCamera(
            w, h, draw(st.floats(1e-4, 5e-3)), draw(st.floats(-5, w + 5)), draw(st.floats(-5, h + 5))
        )
    depth = rng.uniform(0.1, 4.0, (h, w)).astype(np.float32)
    if snap_mm:
        depth = to_metres(from_metres(depth, 0.001), 0.001)
    valid = rng.random((h, w)) < draw(st.floats(0.2, 1.0))
    valid.flat[draw(st.integers(0, h * w - 1))] = True
    depth[~valid] = 0
    use_colour = draw(st.booleans()) if colour is None else colour
    intensity = None
    if use_colour:
        intensity = rng.integers(0, 256, (h, w, 3) if draw(st.booleans()) else (h, w), dtype=np.uint8)
    source = SceneSource(path=Path("memory"), format="synthetic", content_hash=sha256_arrays(depth))
    return Scene(depth, valid, camera, source, draw(rigid_poses()), intensity)


def snap_points(scene: Scene) -> Scene:
    """The same Scene with its point map snapped to the float32 millimetre grid (as files hold)."""
    points = scene.point_map()
    snapped = to_metres(from_metres(points, 0.001), 0.001)
    depth = np.where(scene.valid, snapped[..., 2], np.float32(0)).astype(np.float32)
    return Scene(depth, scene.valid, scene.camera, scene.source, scene.T_world_camera, scene.intensity, snapped)


def fixed_scene(model: str = "pinhole", h: int = 6, w: int = 8, seed: int = 0) -> Scene:
    """A deterministic small Scene with grey intensity (for example-based tests)."""
    rng = np.random.default_rng(seed)
    if model == "pinhole":
        camera = PinholeCamera(w, h, 500.0, 510.0, w / 2, h / 2)
    else:
        camera = TelecentricCamera(w, h, 0.001, w / 2, h / 2)
    depth = to_metres(from_metres(rng.uniform(0.4, 0.9, (h, w)).astype(np.float32), 0.001), 0.001)
    valid = rng.random((h, w)) < 0.8
    valid[0, 0] = True
    depth[~valid] = 0
    intensity = rng.integers(0, 256, (h, w), dtype=np.uint8)
    return Scene(
        depth, valid, camera, SceneSource(Path("memory"), "synthetic", sha256_arrays(depth)), np.eye(4), intensity
    )
