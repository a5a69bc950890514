"""Candidate geometry from contact pairs: the canonical closing order (which fixes the candidate
ids) and :class:`store.candidates.Candidates` built from 3D contacts."""

from __future__ import annotations

import numpy as np

from store.camera import Camera
from store.candidates import Candidates, candidate_ids


def canonical_closing(contacts_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The canonical contact order of pairs (M, 2, 2): the closing direction c1 -> c2 points into
    [-pi/2, pi/2). Returns ((M,) bool: swap the two contacts, (M,) the angle after the swap)."""
    d = contacts_uv[:, 1] - contacts_uv[:, 0]
    angle = np.arctan2(d[:, 1], d[:, 0])
    swap = (angle >= np.pi / 2) | (angle < -np.pi / 2)
    d = np.where(swap[:, None], -d, d)  # exactly the difference of the swapped pair
    angle = np.arctan2(d[:, 1], d[:, 0])
    return swap, np.where(angle >= np.pi / 2, angle - np.pi, angle)  # rounding at exactly +pi/2


def candidates_from_contacts(
    contacts_m: np.ndarray,
    camera: Camera,
    scene_id: str,
    finger_width_m: float,
    quality: float = 1.0,
    method: str = "ground-truth contacts",
) -> Candidates:
    """Candidates from 3D contact pairs (N, 2, 3) in the camera frame (ground-truth grasps, logged
    pick poses, tests); the closing direction is contact 1 -> contact 2, ordered and angled as the
    sampler's (:func:`canonical_closing`), so the same grasp sampled later gets the same id.
    quality: every candidate's; method: ``sampler["method"]`` of the result."""
    c = np.asarray(contacts_m, dtype=np.float64).reshape(-1, 2, 3)
    uv = np.asarray(camera.project(c.reshape(-1, 3))).reshape(-1, 2, 2)
    swap, angle = canonical_closing(uv)
    c[swap], uv[swap] = c[swap][:, ::-1], uv[swap][:, ::-1]
    d = uv[:, 1] - uv[:, 0]
    centre = c.mean(axis=1)
    f32 = np.float32
    return Candidates(
        ids=candidate_ids(scene_id, uv),
        contacts_uv=uv.astype(f32),
        contacts_m=c.astype(f32),
        center_uv=np.asarray(camera.project(centre)).reshape(-1, 2).astype(f32),
        center_m=centre.astype(f32),
        angle_rad=angle.astype(f32),
        width_m=np.linalg.norm(c[:, 1] - c[:, 0], axis=1).astype(f32),
        width_px=np.linalg.norm(d, axis=1).astype(f32),
        finger_px=(finger_width_m / camera.pixel_size_at(centre[:, 2])).astype(f32),
        quality=np.full(len(c), quality, f32),
        scene_id=scene_id,
        sampler={"method": method},
    )
