"""What the gripper would hit on its way in, seen in the observed depth: the pick-time collision check.

The CNN ranks candidates by their crop alone; a robot cell also refuses to send the gripper into
what its camera can see. :func:`observed_hits` counts, for every candidate at its gripper pose, the
observed points (the scene's point map) inside the gripper's swept volume, and :func:`free_first`
reorders a ranking so the candidates whose count is at most :attr:`CollisionCheckConfig.max_hits`
come first.

Gripper frame (:func:`model.approach.gripper_poses`): origin at the grasp centre, z the approach
direction (the way the gripper moves in), x the closing direction, y = z x x. The volume
(:class:`CollisionCheckConfig`, with the :class:`model.gripper.Gripper`'s sizes):

- two fingers: ``finger_thickness_m`` along x outside the open jaws (``width / 2 + clearance_m``
  from the centre, at most half the largest opening), ``finger_width_m`` along y, from the tips
  ``insertion_m`` past the centre back ``finger_depth_m``;
- the palm behind them: ``palm_width_m`` along x, ``finger_width_m`` along y, ``palm_thickness_m``
  along z;
- both swept back along the approach by ``approach_length_m`` (the approach stroke);
- every face moved out by ``margin_m``, the fingertips' face by ``tip_clearance_m`` more.

This is the volume the simulated ground truth checks (:mod:`sim.labels`), read here from what the
camera sees instead of from the true solids, so it misses what is hidden (under an overhang, in a
stereo hole) and counts depth noise that falls inside. The part being grasped is no exception: the
material between the jaws is outside the volume by construction, the rest of the part is not.

Sampling: each candidate's volume is looked up on a ``grid_px`` x ``grid_px`` grid of pixels
spread evenly over the image box the volume projects to (all candidates at once, no loop), so
``max_hits`` counts sampled pixels, not every pixel.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from model.approach import gripper_poses
from model.gripper import Gripper
from store.errors import ConfigError

#: samples looked up at once by :func:`observed_hits` (poses x grid pixels; bounds its memory)
HITS_CHUNK_SAMPLES = 1 << 20


@dataclass(frozen=True)
class CollisionCheckConfig:
    """How the observed-depth collision check is made (module docstring); lengths in metres."""

    clearance_m: float = 0.005
    """How far each open finger stands beyond its contact (the gripper comes down opened to the
    contact width plus twice this, at most its largest opening)."""
    insertion_m: float = 0.010
    """How far past the grasp centre the fingertips go."""
    palm_thickness_m: float = 0.020
    """The palm's extent along the approach, behind the fingers."""
    margin_m: float = 0.003
    """How much every face of the volume is moved outwards (towards the part grasped too): room for
    depth noise and for the pose's own error."""
    tip_clearance_m: float = 0.003
    """How much further the fingertips' face alone is moved, on top of ``margin_m``: free space
    required under the tips. A part hidden under the one grasped shows in the depth only as a
    surface a few millimetres below the tips (the fingertip collisions the check missed most,
    flange and tee); 3 mm chosen on heaps of other seeds than the held-out ones (README)."""
    max_hits: int = 0
    """Sampled pixels whose point lies inside the volume that are still tolerated (stereo specks)."""
    grid_px: int = 64
    """Pixels sampled per side of each candidate's image box."""
    turn_step_deg: float = 10.0
    """:func:`turn_until_free`: the step by which an approach is turned about the stroke."""
    max_turn_deg: float = 60.0
    """:func:`turn_until_free`: how far an approach is turned at most, either way."""
    max_tilt_deg: float = 60.0
    """:func:`turn_until_free`: turned approaches tilted more than this from the camera's view axis are not used."""

    def __post_init__(self) -> None:
        for key in ("clearance_m", "insertion_m", "palm_thickness_m", "margin_m", "tip_clearance_m"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"collision check: {key} must be a length >= 0, got {value!r}")
        if self.max_hits < 0:
            raise ConfigError(f"collision check: max_hits must be >= 0, got {self.max_hits}")
        if self.grid_px < 2:
            raise ConfigError(f"collision check: grid_px must be at least 2, got {self.grid_px}")
        if not (self.turn_step_deg > 0 and 0 <= self.max_turn_deg <= 180 and 0 < self.max_tilt_deg <= 90):
            raise ConfigError(
                "collision check: need turn_step_deg > 0, 0 <= max_turn_deg <= 180 and 0 < max_tilt_deg <= 90, got "
                f"{self.turn_step_deg}, {self.max_turn_deg}, {self.max_tilt_deg}"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _extents(width_m: np.ndarray, gripper: Gripper, config: CollisionCheckConfig) -> dict[str, Any]:
    """The volume's bounds in the gripper frame: ``inner`` (N,) and ``outer`` (N,) |x| of the
    fingers' faces, ``tip`` / ``base`` z of the fingers' tips / bases, ``start`` z of the swept
    palm's back, ``half_palm`` / ``half_y``."""
    m = config.margin_m
    inner = np.minimum(np.asarray(width_m, np.float64) / 2 + config.clearance_m, gripper.opening_max_m / 2)
    tip = config.insertion_m
    base = tip - gripper.finger_depth_m
    return {
        "inner": np.maximum(inner - m, 0.0),
        "outer": inner + gripper.finger_thickness_m + m,
        "tip": tip + m + config.tip_clearance_m,
        "base": base + m,
        "finger_start": base - gripper.approach_length_m - m,
        "start": base - config.palm_thickness_m - gripper.approach_length_m - m,
        "half_palm": gripper.palm_width_m / 2 + m,
        "half_y": gripper.finger_width_m / 2 + m,
    }


def in_swept_volume(
    points_gripper: np.ndarray, width_m: np.ndarray, gripper: Gripper, config: CollisionCheckConfig
) -> np.ndarray:
    """(N, K) bool: which of each candidate's K points (N, K, 3), in its own gripper frame, lie in
    its swept gripper volume (fingers opened for ``width_m`` (N,) and the palm)."""
    e = _extents(width_m, gripper, config)
    x, y, z = np.abs(points_gripper[..., 0]), np.abs(points_gripper[..., 1]), points_gripper[..., 2]
    in_y = y <= e["half_y"]
    finger = (x >= e["inner"][:, None]) & (x <= e["outer"][:, None]) & (z >= e["finger_start"]) & (z <= e["tip"])
    palm = (x <= e["half_palm"]) & (z >= e["start"]) & (z <= e["base"])
    return in_y & (finger | palm)


def volume_corners(T_camera_gripper: np.ndarray, width_m: np.ndarray, gripper: Gripper,
                   config: CollisionCheckConfig) -> np.ndarray:  # fmt: skip
    """(N, 8, 3) camera-frame corners of the box holding each candidate's swept volume."""
    e = _extents(width_m, gripper, config)
    hx = np.maximum(e["outer"], e["half_palm"])  # (N,)
    signs = np.stack(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0], indexing="ij"), axis=-1).reshape(8, 3)
    local = np.empty((len(hx), 8, 3))
    local[..., 0] = signs[None, :, 0] * hx[:, None]
    local[..., 1] = signs[None, :, 1] * e["half_y"]
    local[..., 2] = np.where(signs[None, :, 2] > 0, e["tip"], e["start"])
    R, t = T_camera_gripper[:, :3, :3], T_camera_gripper[:, :3, 3]
    return np.einsum("nij,nkj->nki", R, local) + t[:, None, :]


def observed_hits(
    point_map: np.ndarray,
    camera: Any,
    T_camera_gripper: np.ndarray,
    width_m: np.ndarray,
    gripper: Gripper,
    config: CollisionCheckConfig,
) -> np.ndarray:
    """(N,) int: sampled observed points inside each candidate's swept gripper volume.

    point_map: (H, W, 3) camera-frame points, metres, NaN where invalid (:meth:`store.scene.Scene.point_map`);
    camera: the scene's camera (``project``); T_camera_gripper: (N, 4, 4) gripper poses; width_m: (N,)
    contact widths. Candidates whose volume projects outside the image count 0.
    """
    T = np.asarray(T_camera_gripper, np.float64).reshape(-1, 4, 4)
    n = len(T)
    width = np.asarray(width_m, np.float64).reshape(n)
    chunk = max(1, HITS_CHUNK_SAMPLES // config.grid_px**2)
    out = [
        _hits(point_map, camera, T[i : i + chunk], width[i : i + chunk], gripper, config) for i in range(0, n, chunk)
    ]
    return np.concatenate(out) if out else np.zeros(0, np.int64)


def _hits(point_map: np.ndarray, camera: Any, T: np.ndarray, width: np.ndarray, gripper: Gripper,
          config: CollisionCheckConfig) -> np.ndarray:  # fmt: skip
    """:func:`observed_hits` of one batch of poses, all at once."""
    n = len(T)
    h, w = point_map.shape[:2]
    corners = volume_corners(T, width, gripper, config)
    corners[..., 2] = np.maximum(corners[..., 2], 1e-3)  # a box reaching behind the camera: clip it
    uv = np.asarray(camera.project(corners))  # (N, 8, 2)
    lo = np.clip(np.floor(uv.min(axis=1)), 0, [w - 1, h - 1])
    hi = np.clip(np.ceil(uv.max(axis=1)), 0, [w - 1, h - 1])
    steps = np.linspace(0.0, 1.0, config.grid_px)
    cols = np.rint(lo[:, 0:1] + steps[None] * (hi[:, 0:1] - lo[:, 0:1])).astype(np.int64)  # (N, G)
    rows = np.rint(lo[:, 1:2] + steps[None] * (hi[:, 1:2] - lo[:, 1:2])).astype(np.int64)
    g = config.grid_px
    flat_rows = np.broadcast_to(rows[:, :, None], (n, g, g)).reshape(n, g * g)
    flat_cols = np.broadcast_to(cols[:, None, :], (n, g, g)).reshape(n, g * g)
    # a box squeezed to one row or column samples the same pixel many times: count each pixel once
    key = flat_rows * w + flat_cols
    order = np.sort(key, axis=1)
    first = np.ones_like(order, bool)
    first[:, 1:] = order[:, 1:] != order[:, :-1]
    points = point_map[order // w, order % w].astype(np.float64)  # (N, G*G, 3)
    local = np.einsum("nji,nkj->nki", T[:, :3, :3], points - T[:, None, :3, 3])  # camera -> gripper frame
    inside = in_swept_volume(np.nan_to_num(local, nan=np.inf), width, gripper, config)
    outside_image = (uv[..., 0].max(axis=1) < 0) | (uv[..., 1].max(axis=1) < 0)
    outside_image |= (uv[..., 0].min(axis=1) > w - 1) | (uv[..., 1].min(axis=1) > h - 1)
    return np.where(outside_image, 0, (inside & first).sum(axis=1))


def free_first(order: np.ndarray, hits: np.ndarray, config: CollisionCheckConfig) -> np.ndarray:
    """The ranking ``order`` (K,) candidate indices, best first, with the candidates whose ``hits``
    (N,) are at most ``config.max_hits`` moved ahead of the others (each group keeps its order):
    the free candidates are tried first, and when none is free the ranking is still there."""
    order = np.asarray(order, np.int64)
    free = np.asarray(hits)[order] <= config.max_hits
    return np.concatenate([order[free], order[~free]])


def blocked_only_on_first(hits: np.ndarray, hits_other: np.ndarray, config: CollisionCheckConfig) -> np.ndarray:
    """(N,) bool: the candidates blocked on one approach (``hits`` (N,) over ``max_hits``) and free
    on the other (``hits_other`` (N,)): where a cell would take the other approach instead."""
    return (np.asarray(hits) > config.max_hits) & (np.asarray(hits_other) <= config.max_hits)


def turned_approaches(v: np.ndarray, closing: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """(N, K, 3) each approach vector ``v`` (N, 3) turned about its stroke ``closing`` (N, 3, unit)
    by each of ``angles_rad`` (K,) (Rodrigues' formula; a ``v`` perpendicular to the stroke stays so)."""
    k = np.asarray(closing, np.float64)[:, None, :]
    v = np.asarray(v, np.float64)[:, None, :]
    a = np.asarray(angles_rad, np.float64)[None, :, None]
    cross = np.cross(k, v)
    along = np.sum(k * v, axis=-1, keepdims=True) * k
    return v * np.cos(a) + cross * np.sin(a) + along * (1 - np.cos(a))


def turn_until_free(
    point_map: np.ndarray,
    camera: Any,
    center_m: np.ndarray,
    closing: np.ndarray,
    v: np.ndarray,
    width_m: np.ndarray,
    gripper: Gripper,
    config: CollisionCheckConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The approach nearest to each predicted one that hits nothing seen in the depth.

    Each approach vector ``v`` (N, 3, camera frame, against the approach direction, as
    :mod:`model.approach`) is turned about its stroke ``closing`` (N, 3) by 0, +-step, +-2 step, ...
    up to ``max_turn_deg``, leaving out directions tilted more than ``max_tilt_deg`` from the view
    axis or pointing away from the camera; of these the least turned one with at most ``max_hits``
    is kept (none free: the one with the fewest hits, the least turned among equals).
    center_m: (N, 3) grasp centres; width_m: (N,).  ->  (v (N, 3), hits (N,) int) for the kept ones.
    """
    n = len(v)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    steps = np.arange(1, int(config.max_turn_deg // config.turn_step_deg) + 1) * config.turn_step_deg
    angles = np.radians(np.concatenate([[0.0], np.stack([steps, -steps], axis=1).ravel()]))  # least turned first
    fan = turned_approaches(v, closing, angles)  # (N, K, 3)
    k = len(angles)
    length = np.linalg.norm(fan, axis=-1)
    tilt_ok = -fan[..., 2] >= length * np.cos(np.radians(config.max_tilt_deg))
    tilt_ok[:, 0] = True  # the prediction itself is always looked at
    T = gripper_poses(np.repeat(center_m, k, axis=0), np.repeat(closing, k, axis=0), fan.reshape(-1, 3))
    hits = observed_hits(point_map, camera, T, np.repeat(width_m, k), gripper, config).reshape(n, k)
    cost = np.where(hits <= config.max_hits, 0, 1 + hits)  # every free direction ties at 0
    cost = np.where(tilt_ok, cost, np.iinfo(np.int64).max)
    best = np.argmin(cost, axis=1)  # the first (least turned) of the cheapest
    rows = np.arange(n)
    return fan[rows, best], hits[rows, best]
