"""Physics hints shown beside a candidate, and the check of a label against them.

Gripper frame (the frame ``T_camera_gripper`` places in the camera frame): origin at the grasp
centre, x along the closing direction (contact 1 -> contact 2), z along the approach (from the
gripper towards the part, i.e. ``-v``), y = z x x along the jaws. The fingers reach
``finger_depth_m`` past the centre along +z and extend as far back again; before closing they
stand open at :func:`pre_grasp_opening` (the contact width plus a margin, at most the stroke).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from model.gripper import Gripper

#: extra opening beyond the contact width before the jaws close, metres (each side gets half)
PRE_GRASP_MARGIN_M = 0.01
#: how many points inside a finger or its approach path count as a collision (stereo noise)
COLLISION_POINTS = 3
#: how far around the gripper clearance is looked for, metres
CLEARANCE_SEARCH_M = 0.03
#: how far past the grasp centre the fingertips must get to hold the part, metres
MIN_FINGER_REACH_M = 0.005


@dataclass(frozen=True)
class PhysicsHints:
    """What physics says about one candidate (angles in radians, lengths in metres).

    width_in_range: the contact width lies inside the gripper's opening range.
    friction_angle_rad: (2,) angle between each contact's outward image-plane normal and the
        direction the finger pushes from, compared against ``friction_limit_rad`` = atan(mu):
        the sampler's own test on the sampler's normals (:func:`model.sampling.contact_friction_angles`).
    closing_points: cloud points between the jaws (the material that would be grasped).
    finger_points: cloud points in the way of the two open fingers between the approach's start
        of the fingers and ``MIN_FINGER_REACH_M`` past the grasp centre (the fingers cannot close).
    finger_reach_m: how far past the grasp centre the fingertips get before touching anything
        (at most ``finger_depth_m``; negative: they stop short of the contacts).
    approach_points: cloud points in the fingers' swept volume along the last
        ``approach_length_m`` of the approach (excluding the part between the jaws).
    clearance_m: smallest distance from the fingers' swept volume (from the start of the approach
        down to ``MIN_FINGER_REACH_M`` past the grasp centre) to a cloud point other than the part
        between the jaws (0 when something is inside; ``CLEARANCE_SEARCH_M`` when nothing is near).
    """

    width_m: float
    opening_min_m: float
    opening_max_m: float
    friction_angle_rad: tuple[float, float]
    friction_limit_rad: float
    closing_points: int
    finger_points: int
    finger_reach_m: float
    approach_points: int
    clearance_m: float

    @property
    def width_in_range(self) -> bool:
        return self.opening_min_m <= self.width_m <= self.opening_max_m

    @property
    def in_friction_cone(self) -> bool:
        return max(self.friction_angle_rad) <= self.friction_limit_rad

    def problems(self) -> list[str]:
        """Plain-language reasons this grasp should fail; empty when physics sees none."""
        out = []
        if not self.width_in_range:
            out.append(
                f"width {self.width_m * 1000:.1f} mm outside the stroke "
                f"{self.opening_min_m * 1000:.0f}-{self.opening_max_m * 1000:.0f} mm"
            )
        if not self.in_friction_cone:
            worst = math.degrees(max(self.friction_angle_rad))
            out.append(f"contact {worst:.0f}° outside the friction cone ({math.degrees(self.friction_limit_rad):.0f}°)")
        if self.closing_points == 0:
            out.append("nothing between the jaws")
        if self.finger_points >= COLLISION_POINTS:
            out.append(f"a finger collides ({points(self.finger_points)}; {reach_text(self.finger_reach_m)})")
        if self.approach_points >= COLLISION_POINTS:
            out.append(f"approach path blocked ({points(self.approach_points)})")
        return out

    def contradiction(self, label: str) -> str | None:
        """A message when ``label`` contradicts the hints (feasible while physics says it fails)."""
        problems = self.problems()
        if label == "feasible" and problems:
            return "labelled feasible, but " + "; ".join(problems)
        return None

    def as_markdown(self) -> str:
        ok, bad = "·", "⚠"
        a1, a2 = (math.degrees(a) for a in self.friction_angle_rad)
        lines = [
            f"{ok if self.width_in_range else bad} opening {self.width_m * 1000:.1f} mm "
            f"(stroke {self.opening_min_m * 1000:.0f}–{self.opening_max_m * 1000:.0f})",
            f"{ok if self.in_friction_cone else bad} friction {a1:.0f}° / {a2:.0f}° "
            f"(cone {math.degrees(self.friction_limit_rad):.0f}°)",
            f"{ok if self.closing_points else bad} {points(self.closing_points)} between the jaws",
            f"{ok if self.finger_points < COLLISION_POINTS else bad} {reach_text(self.finger_reach_m)} "
            f"({points(self.finger_points)} in the way)",
            f"{ok if self.approach_points < COLLISION_POINTS else bad} {points(self.approach_points)} on the approach,"
            f" clearance {self.clearance_m * 1000:.1f} mm",
        ]
        return "  \n".join(lines)


def points(n: int) -> str:
    """``"1 point"``, ``"3 points"``."""
    return f"{n} point" if n == 1 else f"{n} points"


def reach_text(reach_m: float) -> str:
    """How far the fingertips get: past the grasp centre, or short of it (negative reach)."""
    mm = round(reach_m * 1000)
    if mm < 0:
        return f"fingers stop {-mm} mm short of the grasp centre"
    return f"fingers reach {mm} mm past the grasp centre"


def pre_grasp_opening(width_m: float, gripper: Gripper) -> float:
    """How far the jaws stand open before closing on a grasp of ``width_m``, metres."""
    return float(min(gripper.opening_max_m, width_m + PRE_GRASP_MARGIN_M))


def hint_region_corners(T_camera_gripper: np.ndarray, width_m: float, gripper: Gripper) -> np.ndarray:
    """(8, 3) camera-frame corners of the box (gripper frame) holding every point the hints look at:
    the open fingers, their path along the approach and the clearance band around both."""
    outer = pre_grasp_opening(width_m, gripper) / 2 + gripper.finger_thickness_m + CLEARANCE_SEARCH_M
    half_y = gripper.finger_width_m / 2 + CLEARANCE_SEARCH_M
    z0 = -gripper.finger_depth_m - gripper.approach_length_m - CLEARANCE_SEARCH_M
    z1 = gripper.finger_depth_m + CLEARANCE_SEARCH_M
    sx, sy, sz = np.meshgrid([-outer, outer], [-half_y, half_y], [z0, z1], indexing="ij")
    corners = np.stack([sx.ravel(), sy.ravel(), sz.ravel()], axis=1)
    return corners @ T_camera_gripper[:3, :3].T + T_camera_gripper[:3, 3]


def physics_hints(
    points_camera: np.ndarray,
    T_camera_gripper: np.ndarray,
    width_m: float,
    friction_angle_rad: tuple[float, float],
    gripper: Gripper,
) -> PhysicsHints:
    """Hints for one candidate at one gripper pose.

    points_camera: (M, 3) float32 valid cloud points, camera frame, metres (all of them, or at
        least those inside :func:`hint_region_corners`'s box).
    T_camera_gripper: (4, 4) pose of the gripper frame (module docstring) in the camera frame.
    """
    R, t = T_camera_gripper[:3, :3], T_camera_gripper[:3, 3]
    p = (points_camera.astype(np.float64) - t) @ R  # points in the gripper frame
    x, y, z = np.abs(p[:, 0]), np.abs(p[:, 1]), p[:, 2]
    inner = pre_grasp_opening(width_m, gripper) / 2
    outer = inner + gripper.finger_thickness_m
    half_w = gripper.finger_width_m / 2
    depth = gripper.finger_depth_m
    in_jaw_y = y <= half_w
    at_grasp = (z >= -depth) & (z <= depth)
    swept = (z >= -depth - gripper.approach_length_m) & (z < -depth)
    in_finger_x = (x >= inner) & (x <= outer)
    closing = in_jaw_y & at_grasp & (x < width_m / 2)
    footprint = in_jaw_y & in_finger_x
    finger = footprint & (z >= -depth) & (z <= MIN_FINGER_REACH_M)
    ahead = z[footprint & (z >= -depth) & (z <= depth)]
    reach = float(min(ahead.min(), depth)) if ahead.size else depth
    approach = footprint & swept
    # distance from the swept finger boxes (grasp pose and approach path together) to each point
    dx = np.maximum(np.maximum(inner - x, x - outer), 0.0)
    dy = np.maximum(y - half_w, 0.0)
    dz = np.maximum(np.maximum(-depth - gripper.approach_length_m - z, z - MIN_FINGER_REACH_M), 0.0)
    dist = np.sqrt(dx * dx + dy * dy + dz * dz)
    between = (x < inner) & in_jaw_y & at_grasp  # the part being grasped is not an obstacle
    obstacle = dist[~between]
    clearance = float(min(obstacle.min(), CLEARANCE_SEARCH_M)) if obstacle.size else CLEARANCE_SEARCH_M
    return PhysicsHints(
        width_m=float(width_m),
        opening_min_m=gripper.opening_min_m,
        opening_max_m=gripper.opening_max_m,
        friction_angle_rad=(float(friction_angle_rad[0]), float(friction_angle_rad[1])),
        friction_limit_rad=gripper.friction_half_angle_rad,
        closing_points=int(closing.sum()),
        finger_points=int(finger.sum()),
        finger_reach_m=reach,
        approach_points=int(approach.sum()),
        clearance_m=clearance,
    )


def swept_volume_mask(
    points_camera: np.ndarray, T_camera_gripper: np.ndarray, width_m: float, gripper: Gripper
) -> np.ndarray:
    """(M,) bool: the points inside the open fingers' swept volume along the approach, the points
    :func:`physics_hints` counts as ``finger_points`` and ``approach_points`` together.

    The volume is each finger's footprint (across the closing direction from the pre-grasp
    opening to the finger's outer face, ``finger_width_m`` along the jaw) from the start of the
    approach (``finger_depth_m + approach_length_m`` behind the grasp centre) down to
    ``MIN_FINGER_REACH_M`` past it; the part between the jaws is outside it by construction.
    points_camera: (M, 3) camera frame, metres; T_camera_gripper: (4, 4) (module docstring).
    """
    R, t = T_camera_gripper[:3, :3], T_camera_gripper[:3, 3]
    p = (np.asarray(points_camera, dtype=np.float64).reshape(-1, 3) - t) @ R  # gripper frame
    x, y, z = np.abs(p[:, 0]), np.abs(p[:, 1]), p[:, 2]
    inner = pre_grasp_opening(width_m, gripper) / 2
    footprint = (y <= gripper.finger_width_m / 2) & (x >= inner) & (x <= inner + gripper.finger_thickness_m)
    start = -gripper.finger_depth_m - gripper.approach_length_m
    return footprint & (z >= start) & (z <= MIN_FINGER_REACH_M)
