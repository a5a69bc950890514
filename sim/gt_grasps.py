"""Antipodal grasps sampled on the part's mesh in its object frame (the paper's stage-2 source).

The paper makes its approach labels from antipodal grasps sampled "on a 3D object data in its local
coordinate". Here: surface points with outward normals, a ray from each into the part along a
direction inside the friction cone of that point, the exit point as the second contact; pairs whose
distance fits the gripper and whose second normal is inside the cone are kept. Placed at every
instance's pose, those a top-down stereo camera sees as an edge pair (both contacts on the
instance's silhouette, closing direction across the view) become candidates whose contacts are the
*measured* points at their pixels, exactly as the image sampler would report them, and are then
labelled like the sampler's candidates.
"""

from __future__ import annotations

import hashlib

import numpy as np
import trimesh

from model.gripper import Gripper
from model.sampling import candidates_from_contacts
from sim.ground_truth import GroundTruth
from sim.render import GroundTruthImage
from store.candidates import Candidates
from store.open3d_import import open3d
from store.scene import Scene


def object_grasps(mesh: trimesh.Trimesh, gripper: Gripper, samples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Antipodal contact pairs on ``mesh`` (object frame).

    Returns (contacts (G, 2, 3) metres, normals (G, 2, 3) outward unit normals), G <= ``samples``.
    """
    o3d = open3d()
    rng = np.random.default_rng(seed)
    sampled = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    points, faces = sampled[0], sampled[1]
    normals = mesh.face_normals[faces]
    # a direction into the part, inside the friction cone of the first contact
    half = 0.8 * gripper.friction_half_angle_rad
    tangent = np.cross(normals, rng.normal(size=normals.shape))
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    tilt = half * np.sqrt(rng.uniform(size=(len(points), 1)))
    direction = -normals * np.cos(tilt) + tangent * np.sin(tilt)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32))
    )
    # the fingers close from outside: contact 2 is the last exit from the part along the line
    # before a gap wider than the gripper opens (walls of hollow parts are crossed)
    t_exit = np.full(len(points), np.nan)
    n2 = np.zeros_like(normals)
    travelled = np.zeros(len(points))
    active = np.ones(len(points), bool)
    for crossing in range(8):  # exits and entries along each line, a few at most
        start = points + direction * (travelled + 1e-5)[:, None]
        hit = scene.cast_rays(o3d.core.Tensor(np.concatenate([start, direction], axis=1).astype(np.float32)))
        t = hit["t_hit"].numpy().astype(np.float64) + travelled + 1e-5
        normal = hit["primitive_normals"].numpy().astype(np.float64)
        found = active & np.isfinite(t) & (t <= gripper.opening_max_m + 1e-3)
        if crossing % 2 == 0:  # an exit
            t_exit = np.where(found, t, t_exit)
            n2 = np.where(found[:, None], normal, n2)
        else:  # an entry within reach: the part goes on, so only a later exit can be contact 2
            t_exit = np.where(found, np.nan, t_exit)
        active &= found
        travelled = np.where(active, t, travelled)
        if not active.any():
            break
    t = t_exit
    ok = np.isfinite(t) & (t >= gripper.opening_min_m) & (t <= gripper.opening_max_m)
    cos_cone = np.cos(gripper.friction_half_angle_rad)
    ok &= np.sum(n2 * direction, axis=1) >= cos_cone  # leaving the part inside the cone
    second = points + direction * np.where(np.isfinite(t), t, 0.0)[:, None]
    contacts = np.stack([points, second], axis=1)[ok]
    return contacts, np.stack([normals, n2], axis=1)[ok]


_GRASPS: dict[tuple[str, Gripper, int, int], tuple[np.ndarray, np.ndarray]] = {}


def _cached_object_grasps(
    mesh: trimesh.Trimesh, gripper: Gripper, samples: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    digest = hashlib.sha256(
        np.asarray(mesh.vertices, np.float64).tobytes() + np.asarray(mesh.faces, np.int64).tobytes()
    )
    key = (digest.hexdigest(), gripper, samples, seed)
    if key not in _GRASPS:
        if len(_GRASPS) > 8:
            _GRASPS.clear()
        _GRASPS[key] = object_grasps(mesh, gripper, samples, seed)
    return _GRASPS[key]


def scene_candidates(
    scene: Scene,
    gt: GroundTruth,
    image: GroundTruthImage,
    gripper: Gripper,
    count: int,
    rng: np.random.Generator,
    samples: int = 20000,
    max_view_angle_deg: float = 25.0,
) -> Candidates:
    """Up to ``count`` candidates from the part's antipodal grasps at every instance's pose.

    Kept where the closing direction is within ``max_view_angle_deg`` of the image plane, both
    contact normals are within that angle of perpendicular to their viewing ray (silhouette points),
    both contact pixels show this instance and have measured depth. Contacts are the measured
    points at those pixels. ``image`` is the noise-free render of ``gt`` (instance ids).
    """
    contacts, normals = _cached_object_grasps(gt.mesh, gripper, samples, 0)
    if not len(contacts) or not gt.count:
        return candidates_from_contacts(np.zeros((0, 2, 3)), scene.camera, scene.scene_id, gripper.finger_width_m)
    R, t = gt.T_camera_object[:, :3, :3], gt.T_camera_object[:, :3, 3]
    c = np.einsum("nij,gkj->ngki", R, contacts) + t[:, None, None]  # (N, G, 2, 3)
    n = np.einsum("nij,gkj->ngki", R, normals)
    owner = np.broadcast_to(np.arange(gt.count)[:, None], c.shape[:2])
    c, n, owner = c.reshape(-1, 2, 3), n.reshape(-1, 2, 3), owner.reshape(-1)
    u = c[:, 1] - c[:, 0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    sin_limit = np.sin(np.deg2rad(max_view_angle_deg))
    ray = c / np.linalg.norm(c, axis=2, keepdims=True)
    keep = (np.abs(u[:, 2]) < sin_limit) & np.all(np.abs(np.sum(n * ray, axis=2)) < sin_limit, axis=1)
    c, owner = c[keep], owner[keep]
    uv = scene.camera.project(c)
    col, row = np.rint(uv[..., 0]).astype(np.int64), np.rint(uv[..., 1]).astype(np.int64)
    inside = np.all((col >= 0) & (col < scene.width) & (row >= 0) & (row < scene.height), axis=1)
    col, row = np.where(inside[:, None], col, 0), np.where(inside[:, None], row, 0)
    seen = inside & np.all(image.instance[row, col] == owner[:, None], axis=1) & np.all(scene.valid[row, col], axis=1)
    idx = np.flatnonzero(seen)
    if len(idx) > count:
        idx = np.sort(rng.choice(idx, count, replace=False))
    measured = scene.camera.lift(uv[idx], scene.depth[row[idx], col[idx]].astype(np.float64))
    return candidates_from_contacts(measured, scene.camera, scene.scene_id, gripper.finger_width_m)
