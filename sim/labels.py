"""Ground-truth labels of grasp candidates on a synthetic scene (both training stages).

Stage 1 (feasible / infeasible), judged against the meshes and poses, not the noisy depth:

1. *Contacts.* The fingers close along the candidate's closing direction ``u`` on the line through
   ``P' = P + closing_depth_m * z`` (``P`` the candidate's centre, ``z`` the view axis: the pads
   sit a little below the rim the depth edges show). Two rays cast inwards from the open fingers
   (``width/2 + clearance_m`` either side of ``P'``) find what each finger touches first: both must
   enter the *same part instance* (not the bin, not two parts), and the candidate's own contacts
   (lifted from depth) must lie within ``contact_tolerance_m`` of that instance's surface.
2. *Antipodal.* The outward mesh normals at those two touch points lie inside the friction cone
   about the closing line (angle to ``-u`` at contact 1 and to ``u`` at contact 2 at most
   ``atan(mu)``), and their distance is inside the gripper's opening range.
3. *Occlusion.* At most ``max_occluded_fraction`` of the instance's camera-facing surface is hidden
   from the camera by other parts or the bin.
4. *Torque* (the paper's wrench criterion). Lifted, the part hangs from the contact line; gravity
   acts at its centre of mass (from the mesh, and its mass from the mesh volume and
   ``GroundTruth.density_kg_m3``). Two soft-finger contacts pressed with ``grip_force_n`` resist
   the load's component across the contact line ``f_t`` by friction (up to ``2 mu F``) and its
   torque about the contact line ``tau`` by torsional friction over a contact patch of radius
   ``contact_patch_m`` (up to ``2 (2/3) mu F a``); the grasp holds when
   ``(f_t / 2 mu F)^2 + (tau / (4/3) mu F a)^2 <= 1`` (an elliptic limit surface). A grasp far
   from the centre of mass of a long, heavy part fails here.
5. *Collision.* Some approach of the approach set (below) moves the gripper in without touching anything.

The approach set is the plane perpendicular to the stroke (``approach_samples`` around the circle,
those within ``max_tilt_deg`` of "up" kept) **plus straight down** the camera axis (the 4-DoF
approach, ``v = [0, 0, -L]``). For the perpendicular approaches the fingers close along the
candidate's stroke; for the straight-down one they close on the horizontal line a 4-DoF gripper
closes on (:meth:`SceneLabeller.judge`), so checks 1-5 are made for both routes. A candidate is
**stage-1 feasible when some approach in the set succeeds**; ``feasible_4dof`` (the straight-down
approach succeeds) is kept separately, and each route keeps the reason it failed (``reason``:
the perpendicular route, ``reason_4dof``: straight down; ``reason`` is 0 when either succeeds).

Stage 2 (the approach label, METHOD.md): each perpendicular approach is swept in against the part
itself in its object frame, then against the other parts and the bin in the heap. Of the
successful approaches of the set (the collision-free perpendicular ones when that route's checks
pass, straight down when it succeeds) the most upward (smallest dot product with gravity) is the
label; its tip ``P + v`` projected into the crop (:func:`model.approach.approach_dot_in_crop`) is
the positive pixel.

The gripper's volume (gripper frame: origin between the touch points, z the approach direction, x
the closing direction): two fingers (``finger_thickness_m`` along x outside the open width,
``finger_width_m`` along y, ``finger_depth_m`` along z with the tips ``insertion_m`` past the
closing line), a palm behind them (``palm_width_m`` along x, ``palm_thickness_m`` along z), and
both swept back along the approach by ``approach_length_m`` (the approach stroke). Collision is a
lookup of points filling that volume in voxel grids (:mod:`sim.occupancy`).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import trimesh

from model.gripper import Gripper
from sim.ground_truth import GroundTruth
from sim.occupancy import FREE, HeapGrid, ObjectGrid
from sim.render import GroundTruthImage, SceneGeometry, render_ground_truth
from store.candidates import Candidates
from store.errors import ConfigError

#: why a candidate is infeasible (the first check it fails); 0 = feasible.
REASONS = (
    "feasible",
    "no_touch",  # a finger's ray hits nothing, or starts inside a solid
    "not_one_part",  # the fingers touch two parts, or the bin
    "contact_off_part",  # the candidate's own contacts are not on that part
    "not_antipodal",  # outside the friction cone
    "width",  # outside the gripper's opening range
    "occluded",  # the part is mostly hidden
    "collision",  # every approach collides
    "torque",  # gravity's torque about the contact line exceeds the friction (checked before collision)
)

#: the order checks are made in (a reason's code is its index in REASONS, which stays stable)
CHECK_ORDER = ("no_touch", "not_one_part", "contact_off_part", "not_antipodal", "width", "occluded", "torque",
               "collision")  # fmt: skip
GRAVITY_M_S2 = 9.81
#: the density of a part whose ground truth records none (steel), kg/m^3
DEFAULT_DENSITY_KG_M3 = 7800.0


@dataclass(frozen=True)
class LabelConfig:
    """How ground-truth labels are computed (see the module docstring); stored with a dataset."""

    contact_tolerance_m: float = 0.004
    closing_depth_m: float = 0.004
    clearance_m: float = 0.005
    insertion_m: float = 0.010
    palm_thickness_m: float = 0.020
    approach_samples: int = 36
    max_tilt_deg: float = 60.0
    max_occluded_fraction: float = 0.5
    object_voxel_m: float = 0.0015
    heap_voxel_m: float = 0.002
    point_spacing_m: float = 0.0035
    surface_samples: int = 3000
    grip_force_n: float = 80.0
    contact_patch_m: float = 0.005

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"labels: {key} must be positive, got {value!r}")
        if not self.max_tilt_deg <= 90:
            raise ConfigError(f"labels: max_tilt_deg must be at most 90, got {self.max_tilt_deg}")
        if self.max_occluded_fraction > 1:
            raise ConfigError(f"labels: max_occluded_fraction must be at most 1, got {self.max_occluded_fraction}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class GraspLabels:
    """Labels of N candidates, struct of arrays (camera frame, metres).

    feasible: (N,) bool, the stage-1 label (some approach of the set succeeds). reason: (N,) int8
    index into :data:`REASONS`, why the perpendicular route fails (0 where the candidate is
    feasible by either route). instance: (N,) int16 the part both fingers touch (-1 none).
    touch_m: (N, 2, 3) the touch points (NaN where none). width_m: (N,) their distance.
    occluded_fraction: (N,) of that part. approach_v: (N, 3) the stage-2 approach vector (length
    L; the most upward successful approach of the set), NaN where there is none. tilt_deg: (N,)
    angle between ``approach_v`` and "up". feasible_4dof: (N,) bool, the 4-DoF grasp (straight
    down the camera's z axis, fingers closing perpendicular to it) succeeds:
    :meth:`SceneLabeller.judge` with ``v = [0, 0, -L]``; reason_4dof: (N,) int8 why it fails.
    feasible_6dof: (N,) bool, the perpendicular route succeeds (some collision-free perpendicular
    approach); reason_6dof: (N,) int8 why it fails (kept also where the straight-down route succeeds).
    """

    feasible: np.ndarray
    reason: np.ndarray
    instance: np.ndarray
    touch_m: np.ndarray
    width_m: np.ndarray
    occluded_fraction: np.ndarray
    approach_v: np.ndarray
    tilt_deg: np.ndarray
    feasible_4dof: np.ndarray
    reason_4dof: np.ndarray
    feasible_6dof: np.ndarray
    reason_6dof: np.ndarray

    def __len__(self) -> int:
        return len(self.feasible)

    def reason_counts(self, route: str = "label") -> dict[str, int]:
        """Candidates per reason: of the stage-1 label (``label``), or of one route (``6dof``, ``4dof``)."""
        reason = {"label": self.reason, "6dof": self.reason_6dof, "4dof": self.reason_4dof}[route]
        counts = np.bincount(reason.astype(np.int64), minlength=len(REASONS))
        return {name: int(c) for name, c in zip(REASONS, counts, strict=True)}


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)


def _lattice(lo: np.ndarray, hi: np.ndarray, spacing: float) -> np.ndarray:
    """Points filling the box [lo, hi] (both (3,)) with at most ``spacing`` between neighbours."""
    axes = [np.linspace(lo[k], hi[k], max(2, int(np.ceil((hi[k] - lo[k]) / spacing)) + 1)) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def gripper_volume(gripper: Gripper, config: LabelConfig) -> tuple[np.ndarray, np.ndarray]:
    """Points filling the swept gripper, gripper frame, for a zero opening.

    Returns (points (M, 3), side (M,) float64: +1 right finger, -1 left finger, 0 palm). Finger
    points are placed for an opening ``w`` (between the inner faces) at ``x + side * w / 2``.
    """
    g, c = gripper, config
    sweep = g.approach_length_m
    tip = c.insertion_m
    base = tip - g.finger_depth_m
    finger = _lattice(
        np.array([0.0, -g.finger_width_m / 2, base - sweep]), np.array([g.finger_thickness_m, g.finger_width_m / 2, tip]),
        c.point_spacing_m,
    )  # fmt: skip
    palm = _lattice(
        np.array([-g.palm_width_m / 2, -g.finger_width_m / 2, base - c.palm_thickness_m - sweep]),
        np.array([g.palm_width_m / 2, g.finger_width_m / 2, base]),
        c.point_spacing_m,
    )
    points = np.concatenate([finger, finger * np.array([-1.0, 1.0, 1.0]), palm])
    side = np.concatenate([np.ones(len(finger)), -np.ones(len(finger)), np.zeros(len(palm))])
    return points, side


def occluded_fractions(
    geometry: SceneGeometry, gt: GroundTruth, image: GroundTruthImage, samples: int, tolerance_m: float = 0.002
) -> np.ndarray:
    """(N,) fraction of each instance's camera-facing surface hidden by other parts or the bin
    (or outside the image), from ``samples`` fixed surface points per instance."""
    sampled = trimesh.sample.sample_surface(gt.mesh, samples, seed=0)
    points, faces = sampled[0], sampled[1]
    normals = gt.mesh.face_normals[faces]
    R, t = gt.T_camera_object[:, :3, :3], gt.T_camera_object[:, :3, 3]
    X = np.einsum("nij,mj->nmi", R, points) + t[:, None]  # (N, M, 3)
    n = np.einsum("nij,mj->nmi", R, normals)
    facing = np.sum(n * X, axis=-1) < 0
    camera = gt.camera.left
    uv = camera.project(X)
    col, row = np.rint(uv[..., 0]).astype(np.int64), np.rint(uv[..., 1]).astype(np.int64)
    inside = (col >= 0) & (col < camera.width) & (row >= 0) & (row < camera.height) & (X[..., 2] > 0)
    col, row = np.where(inside, col, 0), np.where(inside, row, 0)
    seen_depth = image.depth[row, col]
    seen_id = image.instance[row, col]
    own = np.arange(len(X))[:, None]
    hidden = ~inside | ((seen_depth < X[..., 2] - tolerance_m) & (seen_id != own))
    return np.sum(facing & hidden, axis=1) / np.maximum(np.sum(facing, axis=1), 1)


_OBJECT_GRIDS: dict[tuple[str, float], ObjectGrid] = {}


def cached_object_grid(mesh: trimesh.Trimesh, voxel_m: float) -> ObjectGrid:
    """:meth:`ObjectGrid.from_mesh`, remembered per mesh geometry and voxel size in this process."""
    digest = hashlib.sha256(
        np.asarray(mesh.vertices, np.float64).tobytes() + np.asarray(mesh.faces, np.int64).tobytes()
    )
    key = (digest.hexdigest(), float(voxel_m))
    if key not in _OBJECT_GRIDS:
        if len(_OBJECT_GRIDS) > 8:
            _OBJECT_GRIDS.clear()
        _OBJECT_GRIDS[key] = ObjectGrid.from_mesh(mesh, voxel_m)
    return _OBJECT_GRIDS[key]


class SceneLabeller:
    """Labels candidates on one synthetic scene from its ground truth.

    Building it renders the noise-free scene, voxelises the part and the heap and computes every
    instance's occluded fraction (about 2 s here); :meth:`label` and :meth:`judge` then take a
    batch of candidates at a time. ``object_grid`` may be passed in to reuse it across scenes of
    the same part.
    """

    def __init__(
        self, gt: GroundTruth, gripper: Gripper, config: LabelConfig, object_grid: ObjectGrid | None = None,
        rendered: tuple[SceneGeometry, GroundTruthImage] | None = None,
    ) -> None:  # fmt: skip
        self.gt, self.gripper, self.config = gt, gripper, config
        if rendered is None:  # the capture's own geometry and noise-free render may be passed in instead
            self.geometry = SceneGeometry.from_poses(gt.mesh, gt.T_camera_object, gt.bin_mesh_camera())
            self.image = render_ground_truth(self.geometry, gt.camera.left)
        else:
            self.geometry, self.image = rendered
        self.object_grid = object_grid or cached_object_grid(gt.mesh, config.object_voxel_m)
        self.heap_grid = HeapGrid.build(
            gt.bin, self.object_grid, gt.T_world_camera @ gt.T_camera_object, config.heap_voxel_m
        )
        self.occluded = occluded_fractions(self.geometry, gt, self.image, config.surface_samples)
        self.volume, self.volume_side = gripper_volume(gripper, config)
        self.up = _unit(gt.up_camera)
        density = float(gt.part.get("density_kg_m3", DEFAULT_DENSITY_KG_M3))
        self.mass_kg = abs(float(gt.mesh.volume)) * density
        self.com_object = np.asarray(gt.mesh.center_mass, dtype=np.float64)

    def holds_against_gravity(self, touch: np.ndarray, instance: np.ndarray) -> np.ndarray:
        """Check 4 (torque): (N,) bool, the grasp on ``touch`` (N, 2, 3) touch points of part
        ``instance`` (N,) holds the part's weight (module docstring); False where there is no touch."""
        n = len(touch)
        ok = np.isfinite(touch).all(axis=(1, 2)) & (instance >= 0)
        out = np.zeros(n, bool)
        if not ok.any():
            return out
        T = self.gt.T_camera_object[instance[ok].astype(np.int64)]
        com = np.einsum("nij,j->ni", T[:, :3, :3], self.com_object) + T[:, :3, 3]
        t = touch[ok]
        u = _unit(t[:, 1] - t[:, 0])
        weight = -self.up * self.mass_kg * GRAVITY_M_S2  # (3,) newtons, camera frame
        torque = np.cross(com - t.mean(axis=1), weight)
        tau = np.abs(np.sum(torque * u, axis=1))
        f_along = np.sum(weight * u, axis=1)
        f_t = np.sqrt(np.maximum(weight @ weight - f_along**2, 0.0))
        mu, force = self.gripper.mu, self.config.grip_force_n
        load = (f_t / (2 * mu * force)) ** 2 + (tau / (4 / 3 * mu * force * self.config.contact_patch_m)) ** 2
        out[ok] = load <= 1.0
        return out

    # --- checks 1-4 -------------------------------------------------------------------------------

    def _touch(self, candidates: Candidates, approach: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Checks 1-4 for every candidate: touch points, instance, width and the failing reason.

        approach: (N, 3) unit approach directions, or None for approaches perpendicular to the
        candidate's stroke (the fingers then close along the stroke, pads ``closing_depth_m`` down
        the view axis). With an approach, the fingers close perpendicular to it (the stroke with its
        component along the approach removed), ``closing_depth_m`` along it: a straight-down
        approach on a tilted part closes on a horizontal line, as a 4-DoF gripper does.
        """
        g, c = self.gripper, self.config
        n = len(candidates)
        u = candidates.closing_m
        centre = candidates.center_m.astype(np.float64)
        if approach is None:
            P = centre + c.closing_depth_m * np.array([0.0, 0.0, 1.0])
        else:
            a = _unit(np.asarray(approach, dtype=np.float64).reshape(n, 3))
            u = _unit(u - np.sum(u * a, axis=1, keepdims=True) * a)
            P = centre + c.closing_depth_m * a
        r_open = np.minimum(candidates.width_m.astype(np.float64) / 2 + c.clearance_m, g.opening_max_m / 2)
        origins = np.concatenate([P - u * r_open[:, None], P + u * r_open[:, None]])
        dirs = np.concatenate([u, -u])
        t, ids, normals = self.geometry.cast(origins, dirs)
        t1, t2, id1, id2 = t[:n], t[n:], ids[:n], ids[n:]
        n1, n2 = normals[:n].astype(np.float64), normals[n:].astype(np.float64)
        entering = (np.sum(n1 * u, axis=1) < 0) & (np.sum(n2 * -u, axis=1) < 0)
        touched = np.isfinite(t1) & np.isfinite(t2) & (t1 + t2 < 2 * r_open) & entering
        one_part = touched & (id1 == id2) & (id1 >= 0)
        instance = np.where(one_part, id1, -1).astype(np.int16)

        near, near_id, _ = self.geometry.closest(candidates.contacts_m.reshape(-1, 3))
        dist = np.linalg.norm(near.reshape(n, 2, 3) - candidates.contacts_m, axis=2)
        on_part = np.all((near_id.reshape(n, 2) == instance[:, None]) & (dist <= c.contact_tolerance_m), axis=1)

        cos_cone = np.cos(np.arctan(g.mu))
        antipodal = (np.sum(n1 * -u, axis=1) >= cos_cone) & (np.sum(n2 * u, axis=1) >= cos_cone)
        width = np.where(touched, 2 * r_open - t1 - t2, np.nan)
        width_ok = (width >= g.opening_min_m) & (width <= g.opening_max_m)
        occluded = np.where(instance >= 0, self.occluded[np.maximum(instance, 0)], np.nan)
        visible = occluded <= c.max_occluded_fraction

        t1f, t2f = np.where(np.isfinite(t1), t1, 0.0), np.where(np.isfinite(t2), t2, 0.0)
        touch = np.stack([origins[:n] + u * t1f[:, None], origins[n:] - u * t2f[:, None]], axis=1)
        touch[~touched] = np.nan
        checks = {
            "no_touch": touched, "not_one_part": one_part, "contact_off_part": on_part, "not_antipodal": antipodal,
            "width": width_ok, "occluded": visible, "torque": self.holds_against_gravity(touch, instance),
        }  # fmt: skip
        reason = np.zeros(n, np.int8)
        for name in reversed(CHECK_ORDER[:-1]):  # the first failing check wins (collision comes later)
            reason[~checks[name]] = REASONS.index(name)
        return {"reason": reason, "instance": instance, "touch": touch, "width": width, "occluded": occluded, "u": u}

    # --- collision ------------------------------------------------------------------------------

    def collision_free(self, origin: np.ndarray, closing: np.ndarray, approach: np.ndarray, opening: np.ndarray,
                       instance: np.ndarray) -> np.ndarray:  # fmt: skip
        """Whether the gripper sweeps in without collision.

        origin: (N, 3) point between the touch points, camera frame; closing: (N, 3) unit;
        approach: (N, K, 3) unit approach directions (the way the fingers move in); opening: (N,)
        distance between the open fingers' inner faces; instance: (N,) the grasped part (its own
        solid is tested in its object frame, every other solid in the heap).  ->  (N, K) bool.
        """
        n, k = approach.shape[:2]
        out = np.zeros((n, k), bool)
        m = len(self.volume)
        per_chunk = max(1, 2_000_000 // max(1, k * m))
        vol = self.volume.astype(np.float32).T  # (3, M)
        side = self.volume_side.astype(np.float32)
        T_wc = self.gt.T_world_camera
        for start in range(0, n, per_chunk):  # batches of candidates, each fully vectorised
            sl = slice(start, min(n, start + per_chunk))
            z = approach[sl]
            x = _unit(closing[sl, None, :] - np.sum(closing[sl, None, :] * z, axis=-1, keepdims=True) * z)
            R = np.stack([x, np.cross(z, x), z], axis=-1)  # (B, K, 3, 3) gripper -> camera
            offset = (side[None, :] * opening[sl, None].astype(np.float32) / 2)[:, None, None, :]  # (B, 1, 1, M)
            inst = instance[sl]
            T_co = self.gt.T_camera_object[np.maximum(inst, 0)]
            # object frame of the grasped part: R_oc (R p + o - t)
            R_obj = np.einsum("bji,bkjl->bkil", T_co[:, :3, :3], R).astype(np.float32)
            o_obj = np.einsum("bji,bj->bi", T_co[:, :3, :3], origin[sl] - T_co[:, :3, 3]).astype(np.float32)
            pts = R_obj @ vol  # (B, K, 3, M), then the same sums in place
            pts += R_obj[..., :, 0:1] * offset
            pts += o_obj[:, None, :, None]
            hit_self = self.object_grid.hits_t(pts).any(axis=-1) & (inst >= 0)[:, None]
            # world frame for the heap, for the candidates whose approaches do not all hit their own part
            rows = np.flatnonzero(~hit_self.all(axis=1))
            if not len(rows):
                continue
            R_w = (T_wc[:3, :3] @ R).astype(np.float32)[rows]  # the same products as for every row
            o_w = (origin[sl] @ T_wc[:3, :3].T + T_wc[:3, 3]).astype(np.float32)[rows]
            pts = R_w @ vol
            pts += R_w[..., :, 0:1] * offset[rows]
            pts += o_w[:, None, :, None]
            label = self.heap_grid.lookup_t(pts)
            hit_other = ((label != FREE) & (label != inst[rows, None, None])).any(axis=-1)
            out[start + rows] = ~hit_self[rows] & ~hit_other
        return out

    def most_upward_free(
        self, origin: np.ndarray, closing: np.ndarray, v_hat: np.ndarray, allowed: np.ndarray, opening: np.ndarray,
        instance: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        """Index (N,) of the most upward collision-free allowed approach in ``v_hat`` (N, K, 3)
        (-1 where none): directions are tried from the most upward down, each candidate stopping
        at its first free one."""
        n = len(origin)
        upness = np.where(allowed, v_hat @ self.up, -np.inf)
        order = np.argsort(-upness, axis=1, kind="stable")
        best = np.full(n, -1, np.int64)
        open_ = np.arange(n)
        for rank in range(v_hat.shape[1]):  # rounds over directions; candidates batched in each
            k = order[open_, rank]
            usable = np.isfinite(upness[open_, k])
            open_, k = open_[usable], k[usable]
            if not len(open_):
                break
            a = -v_hat[open_, k][:, None, :]
            free = self.collision_free(origin[open_], closing[open_], a, opening[open_], instance[open_])[:, 0]
            best[open_[free]] = k[free]
            open_ = open_[~free]
        return best

    def approach_directions(self, closing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Approach vectors on the plane perpendicular to each stroke, within the tilt limit.

        closing: (N, 3) unit.  ->  (v_hat (N, K, 3) unit vectors (tip direction, against the
        approach), allowed (N, K) bool), K = ``approach_samples``; index 0 is the most upward.
        """
        up = self.up
        e1 = up - np.sum(closing * up, axis=1, keepdims=True) * closing
        flat = np.linalg.norm(e1, axis=1) < 1e-6  # stroke along gravity: any perpendicular will do
        e1[flat] = np.cross(closing[flat], [1.0, 0.0, 0.0])
        e1 = _unit(e1)
        e2 = np.cross(closing, e1)
        theta = 2 * np.pi * np.arange(self.config.approach_samples) / self.config.approach_samples
        v_hat = np.cos(theta)[None, :, None] * e1[:, None] + np.sin(theta)[None, :, None] * e2[:, None]
        allowed = v_hat @ up >= np.cos(np.deg2rad(self.config.max_tilt_deg))
        return v_hat, allowed

    # --- public ---------------------------------------------------------------------------------

    def label(self, candidates: Candidates) -> GraspLabels:
        """Stage-1 and stage-2 labels of ``candidates`` (detected on this scene's depth image)."""
        n = len(candidates)
        touch = self._touch(candidates)
        ok = touch["reason"] == 0
        L = self.gripper.approach_length_m
        approach_v = np.full((n, 3), np.nan)
        upness = np.full(n, -np.inf)  # of the best perpendicular approach
        has_free = np.zeros(n, bool)
        idx = np.flatnonzero(ok)
        if len(idx):
            u = touch["u"][idx]
            inst = touch["instance"][idx].astype(np.int64)
            v_hat, allowed = self.approach_directions(u)
            origin = touch["touch"][idx].mean(axis=1)
            opening = np.minimum(touch["width"][idx] + 2 * self.config.clearance_m, self.gripper.opening_max_m)
            best = self.most_upward_free(origin, u, v_hat, allowed, opening, inst)
            good = best >= 0
            has_free[idx] = good
            chosen = v_hat[np.arange(len(idx)), np.maximum(best, 0)]
            approach_v[idx[good]] = L * chosen[good]
            upness[idx[good]] = chosen[good] @ self.up
        reason = touch["reason"].copy()
        reason[ok & ~has_free] = REASONS.index("collision")
        straight = np.broadcast_to(np.array([0.0, 0.0, -L]), (n, 3))
        four = self.judge(candidates, straight)
        feasible_4dof = four["success"]
        # the straight-down approach is the label where it succeeds and is more upward than the best perpendicular one
        take_straight = feasible_4dof & (np.array([0.0, 0.0, -1.0]) @ self.up > upness)
        approach_v[take_straight] = straight[take_straight]
        feasible = has_free | feasible_4dof
        tilt = np.full(n, np.nan)
        tilt[feasible] = np.rad2deg(np.arccos(np.clip(_unit(approach_v[feasible]) @ self.up, -1, 1)))
        instance = np.where(has_free | ~feasible_4dof, touch["instance"], four["instance"]).astype(np.int16)
        return GraspLabels(
            feasible=feasible,
            reason=np.where(feasible, 0, reason).astype(np.int8),
            reason_6dof=reason.astype(np.int8),
            instance=instance,
            touch_m=touch["touch"],
            width_m=touch["width"],
            occluded_fraction=touch["occluded"],
            approach_v=approach_v,
            tilt_deg=tilt,
            feasible_4dof=feasible_4dof,
            reason_4dof=four["reason"].astype(np.int8),
            feasible_6dof=has_free,
        )

    def judge(self, candidates: Candidates, approach_v: np.ndarray) -> dict[str, np.ndarray]:
        """Would these grasps succeed with these approach vectors? (the simulated pick)

        approach_v: (N, 3) camera frame (any length; against the approach direction, as
        ``model.approach``). Returns ``success`` (N,) bool = checks 1-4 pass and the gripper sweeps
        in along ``-approach_v`` without collision; ``reason`` (N,) int8 (:data:`REASONS`);
        ``instance`` (N,) int16, the part that would be picked (-1 where none).
        """
        approach = -_unit(np.asarray(approach_v, dtype=np.float64).reshape(len(candidates), 3))
        touch = self._touch(candidates, approach)
        ok = touch["reason"] == 0
        idx = np.flatnonzero(ok)
        free = np.zeros(len(candidates), bool)
        if len(idx):
            a = approach[idx][:, None, :]
            origin = touch["touch"][idx].mean(axis=1)
            opening = np.minimum(touch["width"][idx] + 2 * self.config.clearance_m, self.gripper.opening_max_m)
            free[idx] = self.collision_free(
                origin, touch["u"][idx], a, opening, touch["instance"][idx].astype(np.int64)
            )[:, 0]
        reason = touch["reason"].copy()
        reason[ok & ~free] = REASONS.index("collision")
        return {"success": reason == 0, "reason": reason, "instance": touch["instance"]}
