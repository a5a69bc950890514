"""A robot's logged gripper pose against the sampled candidates: match within a tolerance, or
make a candidate of it.

Gripper frame as :mod:`annotator.physics`: origin at the grasp centre, x the closing direction,
z the approach. A candidate is a 4-DoF grasp (centre, closing direction, width), so a pose
matches a candidate when the centres lie within ``position_m`` and the closing directions
(either sign: the jaws are symmetric) within ``angle_deg``; the approach direction is the
executed one, kept with the attempt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from model.gripper import Gripper
from model.sampling import candidates_from_contacts
from store.camera import Camera
from store.candidates import Candidates
from store.errors import ConfigError


@dataclass(frozen=True)
class MatchConfig:
    """Tolerances of a logged pose against a candidate: centre distance (metres) and closing-axis
    angle (degrees, either sign)."""

    position_m: float = 0.005
    angle_deg: float = 15.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position_m) and self.position_m > 0):
            raise ConfigError(f"match position tolerance: must be a positive number of metres, got {self.position_m}")
        if not (math.isfinite(self.angle_deg) and 0 < self.angle_deg <= 90):
            raise ConfigError(f"match angle tolerance: must be in (0, 90] degrees, got {self.angle_deg}")


@dataclass(frozen=True)
class Matches:
    """index: (K,) int64 the matched candidate per pose, -1 for none; distance_m: (K,) centre
    distance to it (inf for none); angle_rad: (K,) closing-axis angle to it (nan for none)."""

    index: np.ndarray
    distance_m: np.ndarray
    angle_rad: np.ndarray


def match_poses(candidates: Candidates, T_camera_gripper: np.ndarray, config: MatchConfig) -> Matches:
    """The nearest candidate (by centre) within both tolerances, for each of K poses.

    T_camera_gripper: (K, 4, 4) camera frame, metres. Vectorised over (K, N) pairs of one scene.
    """
    T = np.asarray(T_camera_gripper, dtype=np.float64).reshape(-1, 4, 4)
    k = len(T)
    if k == 0 or len(candidates) == 0:
        return Matches(np.full(k, -1, np.int64), np.full(k, np.inf), np.full(k, np.nan))
    centres = candidates.center_m.astype(np.float64)  # (N, 3)
    closing = candidates.closing_m  # (N, 3)
    dist = np.linalg.norm(T[:, None, :3, 3] - centres[None], axis=2)  # (K, N)
    cos = np.abs(np.einsum("kd,nd->kn", T[:, :3, 0], closing))
    angle = np.arccos(np.clip(cos, 0.0, 1.0))
    ok = (dist <= config.position_m) & (angle <= math.radians(config.angle_deg))
    masked = np.where(ok, dist, np.inf)
    best = np.argmin(masked, axis=1)
    rows = np.arange(k)
    found = np.isfinite(masked[rows, best])
    return Matches(
        index=np.where(found, best, -1).astype(np.int64),
        distance_m=np.where(found, dist[rows, best], np.inf),
        angle_rad=np.where(found, angle[rows, best], np.nan),
    )


class SceneView(Protocol):
    """What :func:`candidates_from_poses` needs of a scene: its id and camera (a
    :class:`store.scene.Scene`, or a pick import's record of one without its pixels)."""

    @property
    def scene_id(self) -> str: ...

    @property
    def camera(self) -> Camera: ...


def candidates_from_poses(
    scene: SceneView, T_camera_gripper: np.ndarray, width_m: np.ndarray, gripper: Gripper
) -> Candidates:
    """Candidates for K logged poses that matched none: contacts at the centre ± half the width
    along the closing axis, projected through the scene's camera; quality 0 (not sampled).

    T_camera_gripper: (K, 4, 4); width_m: (K,) metres. Contacts are ordered as the sampler orders
    them (image angle in [-π/2, π/2)), so a later sampling of the same grasp gets the same id.
    """
    T = np.asarray(T_camera_gripper, dtype=np.float64).reshape(-1, 4, 4)
    w = np.asarray(width_m, dtype=np.float64).reshape(-1)
    centre, axis = T[:, :3, 3], T[:, :3, 0]
    contacts = np.stack([centre - axis * (w[:, None] / 2), centre + axis * (w[:, None] / 2)], axis=1)  # (K, 2, 3)
    return candidates_from_contacts(
        contacts, scene.camera, scene.scene_id, gripper.finger_width_m, quality=0.0, method="pick-log pose"
    )
