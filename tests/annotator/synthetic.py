"""Scenes and candidates made in memory for the annotator and viewer tests.

A 320 x 256 pinhole camera looks down at a floor 0.80 m away with a 40 x 30 x 50 mm box on it;
candidates grip the box across its 40 mm (feasible-looking) and across its 80 mm diagonal-ish
extent (too wide for the gripper), laid out on a grid so every one has its own centre.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from model.gripper import Gripper
from store.camera import PinholeCamera, pixel_grid
from store.candidates import Candidates, candidate_ids
from store.scene import Scene, SceneSource, sha256_arrays

W, H = 320, 256
FLOOR_M = 0.80
BOX_TOP_M = 0.75
BOX_HALF_M = (0.020, 0.015)

GRIPPER = Gripper(
    name="test-jaw",
    opening_min_m=0.008,
    opening_max_m=0.060,
    finger_width_m=0.012,
    finger_depth_m=0.030,
    finger_thickness_m=0.008,
    palm_width_m=0.090,
    mu=0.5,
    approach_length_m=0.10,
)


def box_scene(seed: int = 0, width: int = W, height: int = H) -> Scene:
    """A box on a floor; ``seed`` shifts the box so different seeds give different scenes."""
    camera = PinholeCamera(width, height, fx=width * 1.2, fy=width * 1.2, cx=width / 2, cy=height / 2)
    shift = 0.004 * seed
    on_top = camera.lift(pixel_grid(width, height), np.asarray(BOX_TOP_M))  # every pixel at the box's top
    x, y = on_top[..., 0], on_top[..., 1]
    on_box = (np.abs(x - shift) <= BOX_HALF_M[0]) & (np.abs(y) <= BOX_HALF_M[1])
    depth = np.where(on_box, BOX_TOP_M, FLOOR_M).astype(np.float32)
    valid = np.ones_like(on_box)
    valid[:4, :4] = False  # a small hole in a corner
    depth[~valid] = 0.0
    intensity = np.where(on_box, 200, 90).astype(np.uint8)
    source = SceneSource(
        path=Path(f"memory-box-{seed}"), format="synthetic", content_hash=sha256_arrays(depth, np.array([seed]))
    )
    return Scene(depth=depth, valid=valid, camera=camera, source=source, intensity=intensity)


def box_candidates(scene: Scene, n: int = 12) -> Candidates:
    """``n`` candidates across the box's x extent at different rows (the first half) and, for the
    rest, wider grasps that span beyond the box (contacts on the floor)."""
    cam = scene.camera
    assert isinstance(cam, PinholeCamera)
    half = BOX_HALF_M[0]
    rows = np.linspace(-BOX_HALF_M[1] * 0.8, BOX_HALF_M[1] * 0.8, n)
    widths = np.where(np.arange(n) < n // 2, 2 * half, 0.080)
    z = np.where(np.arange(n) < n // 2, BOX_TOP_M, FLOOR_M)
    x_box = _box_centre_x(scene)
    c1 = np.stack([x_box - widths / 2, rows, z], axis=1)
    c2 = np.stack([x_box + widths / 2, rows, z], axis=1)
    contacts_m = np.stack([c1, c2], axis=1).astype(np.float32)
    contacts_uv = cam.project(contacts_m).astype(np.float32)
    center_m = contacts_m.mean(axis=1)
    center_uv = cam.project(center_m).astype(np.float32)
    d_uv = contacts_uv[:, 1] - contacts_uv[:, 0]
    angle = np.arctan2(d_uv[:, 1], d_uv[:, 0]).astype(np.float32)
    width_px = np.linalg.norm(d_uv, axis=1).astype(np.float32)
    finger_px = (GRIPPER.finger_width_m * cam.fx / center_m[:, 2]).astype(np.float32)
    quality = np.linspace(0.05, 0.95, n).astype(np.float32)
    return Candidates(
        ids=candidate_ids(scene.scene_id, contacts_uv),
        contacts_uv=contacts_uv,
        contacts_m=contacts_m,
        center_uv=center_uv,
        center_m=center_m.astype(np.float32),
        angle_rad=angle,
        width_m=np.linalg.norm(contacts_m[:, 1] - contacts_m[:, 0], axis=1).astype(np.float32),
        width_px=width_px,
        finger_px=finger_px,
        quality=quality,
        scene_id=scene.scene_id,
        sampler={"test": True},
    )


def _box_centre_x(scene: Scene) -> float:
    """x (metres, camera frame) of the box centre, from the depth image."""
    cam = scene.camera
    assert isinstance(cam, PinholeCamera)
    cols = np.flatnonzero((scene.depth < (BOX_TOP_M + FLOOR_M) / 2).any(axis=0) & scene.valid.all(axis=0))
    u = (cols.min() + cols.max()) / 2
    return float(cam.lift(np.array([u, cam.cy]), np.asarray(BOX_TOP_M))[0])


#: the neighbour of :func:`two_box_scene`: its near face this far beyond the box's +x face, metres
NEIGHBOUR_GAP_M = 0.004


def two_box_scene(width: int = W, height: int = H) -> Scene:
    """The box of :func:`box_scene` (seed 0) with a neighbouring part of the same height
    ``NEIGHBOUR_GAP_M`` beyond its +x face (30 mm wide): a grasp across the box's x extent puts
    a finger into the neighbour; one across its y extent has free space around the fingers."""
    scene = box_scene(0, width, height)
    on_top = scene.camera.lift(pixel_grid(width, height), np.asarray(BOX_TOP_M))
    x, y = on_top[..., 0], on_top[..., 1]
    near = BOX_HALF_M[0] + NEIGHBOUR_GAP_M
    neighbour = (x >= near) & (x <= near + 0.030) & (np.abs(y) <= BOX_HALF_M[1])
    depth = np.where(neighbour & scene.valid, BOX_TOP_M, scene.depth).astype(np.float32)
    source = SceneSource(path=Path("memory-two-boxes"), format="synthetic", content_hash=sha256_arrays(depth))
    return Scene(depth=depth, valid=scene.valid, camera=scene.camera, source=source, intensity=scene.intensity)
