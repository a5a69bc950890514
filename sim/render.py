"""Ensenso-like depth by ray casting (open3d), with the artefacts of a real stereo camera.

Ground truth first: the left camera's rays hit the instance and bin meshes (depth, instance id,
surface normal per pixel). Then what a stereo camera makes of it: no depth where the right camera
cannot see the point (stereo shadow) or where it falls outside the right image, none at grazing
angles, depth noise growing with depth squared (a disparity error, quantised to the disparity
step), and small random holes. Everything is in the left camera frame (OpenCV), metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import trimesh

from sim.camera import StereoCameraConfig
from store.camera import PinholeCamera, TelecentricCamera, pixel_grid
from store.open3d_import import open3d

#: instance-image values that are not a part: the bin, and nothing at all.
BIN_ID = -2
NO_HIT = -1
#: how far the box around a part (:attr:`SceneGeometry.instance_boxes`) stands off its mesh's bounds, metres
BOX_MARGIN_M = 0.002


@dataclass(frozen=True, eq=False)
class GroundTruthImage:
    """Noise-free render. depth: (H, W) float32 metres along z, inf where nothing is hit;
    instance: (H, W) int16 part index, :data:`BIN_ID` or :data:`NO_HIT`; normal: (H, W, 3) float32
    unit outward surface normals, camera frame (0 where nothing is hit)."""

    depth: np.ndarray
    instance: np.ndarray
    normal: np.ndarray


class SceneGeometry:
    """The meshes of one heap in the camera frame, in one open3d ray-casting scene.

    instance_meshes: N meshes (camera frame, metres), one per part instance; bin_mesh: the bin.
    """

    #: (N, 8, 3) camera-frame corners of a box around each instance, where known (:meth:`from_poses`)
    instance_boxes: np.ndarray | None = None
    #: the bin's (vertices, faces), camera frame, where known (:meth:`from_poses`)
    bin_part: tuple[np.ndarray, np.ndarray] | None = None
    #: whether its renders reuse the bin's own (:func:`sim.render_reuse.cast_pixels` decides)
    reuse_background: bool = False

    def __init__(self, instance_meshes: list[trimesh.Trimesh], bin_mesh: trimesh.Trimesh | None) -> None:
        meshes = [*instance_meshes, *([bin_mesh] if bin_mesh is not None else [])]
        self._add([(m.vertices, m.faces) for m in meshes], len(instance_meshes), bin_mesh is not None)

    def _add(self, meshes: list[tuple[np.ndarray, np.ndarray]], count: int, with_bin: bool) -> None:
        """Fill a new ray-casting scene with (vertices, faces) meshes: ``count`` instances, then the bin."""
        o3d = open3d()
        self.scene = o3d.t.geometry.RaycastingScene()
        self.count = count
        ids = []
        for vertices, faces in meshes:  # one per mesh
            ids.append(
                self.scene.add_triangles(
                    o3d.core.Tensor(np.asarray(vertices, dtype=np.float32)),
                    o3d.core.Tensor(np.asarray(faces, dtype=np.uint32)),
                )
            )
        # open3d's geometry id -> our instance id (BIN_ID for the bin)
        self._id_map = np.full(max(ids) + 2, NO_HIT, dtype=np.int16)
        self._id_map[ids[: self.count]] = np.arange(self.count)
        if with_bin:
            self._id_map[ids[-1]] = BIN_ID

    @classmethod
    def from_poses(
        cls, mesh: trimesh.Trimesh, T_camera_object: np.ndarray, bin_mesh_camera: trimesh.Trimesh | None
    ) -> SceneGeometry:
        """One ``mesh`` (object frame) placed at each of the (N, 4, 4) poses."""
        faces = np.asarray(mesh.faces, dtype=np.uint32)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        placed = []
        for T in np.asarray(T_camera_object, dtype=np.float64).reshape(-1, 4, 4):  # one per instance
            if trimesh.util.allclose(T, np.eye(4), 1e-8) or trimesh.transformations.flips_winding(T):  # trimesh's own
                m = mesh.copy().apply_transform(T)
                placed.append((np.asarray(m.vertices), np.asarray(m.faces, dtype=np.uint32)))
            else:  # what Trimesh.apply_transform computes for the vertices, without copying the mesh
                placed.append((trimesh.transformations.transform_points(vertices, T), faces))
        bin_part = None if bin_mesh_camera is None else (np.asarray(bin_mesh_camera.vertices), bin_mesh_camera.faces)
        geometry = cls.from_arrays(placed, bin_part)
        lo, hi = np.asarray(mesh.bounds, np.float64) + np.array([[-BOX_MARGIN_M], [BOX_MARGIN_M]])
        corners = np.stack(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij"), axis=-1).reshape(8, 3)
        T = np.asarray(T_camera_object, dtype=np.float64).reshape(-1, 4, 4)
        geometry.instance_boxes = np.einsum("nij,kj->nki", T[:, :3, :3], corners) + T[:, None, :3, 3]
        geometry.bin_part = bin_part
        return geometry

    @classmethod
    def from_arrays(
        cls, instances: list[tuple[np.ndarray, np.ndarray]], bin_part: tuple[np.ndarray, np.ndarray] | None
    ) -> SceneGeometry:
        """Like the constructor from (vertices (V, 3), faces (F, 3)) pairs, camera frame, metres."""
        geometry = cls.__new__(cls)
        geometry._add([*instances, *([bin_part] if bin_part is not None else [])], len(instances), bin_part is not None)
        return geometry

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of rays (..., 3) + (..., 3) -> (t (...) in units of |direction|, inf if none;
        instance id (...) int16; triangle normal (..., 3) float32)."""
        shape = np.broadcast_shapes(np.shape(origins), np.shape(directions))
        rays = np.empty((*shape[:-1], 6), np.float32)  # each coordinate rounded to float32 as astype would
        rays[..., :3] = origins
        rays[..., 3:] = directions
        return self.cast_rays(rays)

    def cast_rays(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`cast` of rays given as one (..., 6) float32 array (origin, direction)."""
        return self._cast_rays(rays)[:3]

    def _cast_rays(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`cast_rays` and the triangle each ray hits: (..., ) uint32 (open3d's id in its mesh)."""
        o3d = open3d()
        hit = self.scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays, dtype=np.float32)))
        t = hit["t_hit"].numpy()
        gid = np.minimum(hit["geometry_ids"].numpy(), len(self._id_map) - 1)  # INVALID_ID -> NO_HIT slot
        return t, self._id_map[gid], hit["primitive_normals"].numpy(), hit["primitive_ids"].numpy()

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points to (N, 3) query points -> (points (N, 3), instance id (N,) int16,
        triangle normal (N, 3))."""
        o3d = open3d()
        res = self.scene.compute_closest_points(o3d.core.Tensor(np.asarray(points, dtype=np.float32)))
        gid = res["geometry_ids"].numpy().astype(np.int64)
        gid = np.where(gid < len(self._id_map) - 1, gid, len(self._id_map) - 1)
        return res["points"].numpy(), self._id_map[gid], res["primitive_normals"].numpy()


_PIXEL_RAYS: dict[PinholeCamera, dict[str, np.ndarray]] = {}


def pixel_rays(camera: PinholeCamera) -> dict[str, np.ndarray]:
    """Every pixel centre's ray of ``camera``, computed once per camera in this process (read-only):
    ``x``, ``y`` (H, W) float64, :meth:`PinholeCamera.lift`'s factors of the depth
    (``(u - cx) / fx``, ``(v - cy) / fy``); ``cast`` (H, W, 6) float32, rays from the centre through
    each pixel at z = 1 (:meth:`SceneGeometry.cast_rays`); ``unit`` (H, W, 3) float64, their unit directions."""
    if camera not in _PIXEL_RAYS:
        if len(_PIXEL_RAYS) > 4:
            _PIXEL_RAYS.clear()
        uv = pixel_grid(camera.width, camera.height)
        directions = camera.lift(uv, np.ones(uv.shape[:2]))
        cast = np.zeros((camera.height, camera.width, 6), np.float32)
        cast[..., 3:] = directions
        unit = directions / np.linalg.norm(directions, axis=-1, keepdims=True)
        rays = {"x": (uv[..., 0] - camera.cx) / camera.fx, "y": (uv[..., 1] - camera.cy) / camera.fy, "cast": cast,
                "unit": unit}  # fmt: skip
        for array in rays.values():
            array.flags.writeable = False
        _PIXEL_RAYS[camera] = rays
    return _PIXEL_RAYS[camera]


def lift_pixels(camera: PinholeCamera, depth: np.ndarray) -> np.ndarray:
    """(H, W) depth (metres along z) of every pixel -> (H, W, 3) camera-frame points, exactly
    :meth:`PinholeCamera.lift` of the pixel grid (its factors kept per camera)."""
    rays = pixel_rays(camera)
    z = np.asarray(depth, dtype=np.float64)
    return np.stack(np.broadcast_arrays(rays["x"] * z, rays["y"] * z, z), axis=-1)


def render_ground_truth(geometry: SceneGeometry, camera: PinholeCamera | TelecentricCamera) -> GroundTruthImage:
    """Ray-cast every pixel centre of ``camera`` into ``geometry``."""
    if isinstance(camera, PinholeCamera):
        from sim.render_reuse import cast_pixels

        t, inst, normal = cast_pixels(geometry, camera)  # z = 1, so t is the depth
        depth = t
    else:
        uv = pixel_grid(camera.width, camera.height)
        origins, directions = camera.rays(uv)
        origins[..., 2] = -10.0  # start well above anything
        t, inst, normal = geometry.cast(origins, directions)
        depth = t - 10.0
    hit = np.isfinite(depth)
    normal = np.where(hit[..., None], normal, 0.0).astype(np.float32)  # as cast: users take |cos|
    return GroundTruthImage(depth.astype(np.float32), inst.astype(np.int16), normal)


@dataclass(frozen=True, eq=False)
class StereoImage:
    """A simulated Ensenso capture. depth: (H, W) float32 metres, 0 where invalid; valid: (H, W) bool;
    points: (H, W, 3) float32 camera-frame metres, NaN where invalid; intensity: (H, W) uint8;
    reasons: counts of pixels lost to each artefact."""

    depth: np.ndarray
    valid: np.ndarray
    points: np.ndarray
    intensity: np.ndarray
    reasons: dict[str, int]


def stereo_visible(
    geometry: SceneGeometry, config: StereoCameraConfig, gt: GroundTruthImage
) -> tuple[np.ndarray, np.ndarray]:
    """Which left-camera hits the right camera sees: (in its image (H, W) bool, not shadowed (H, W) bool)."""
    from sim.render_reuse import reused_stereo_terms

    reused = reused_stereo_terms(geometry, config, gt)
    if reused is not None:
        return reused["in_right"], reused["unshadowed"]
    return _visible(geometry, config, gt.depth, pixel_rays(config.left))


def _visible(
    geometry: SceneGeometry, config: StereoCameraConfig, depth: np.ndarray, rays: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`stereo_visible` of pixels (...) with ``depth`` (...) and their rays' lift factors
    ``rays["x"]``, ``rays["y"]`` (...) (:func:`pixel_rays`), every shadow ray cast."""
    hit = np.isfinite(depth)
    right = right_rays(config, depth, rays["x"], rays["y"])
    in_right = hit & (right["u"] >= -0.5) & (right["u"] < config.left.width - 0.5)
    t, _, _ = geometry.cast(config.right_origin, right["unit"])
    unshadowed = hit & (np.abs(t - right["dist"]) < config.shadow_tolerance_m)
    return in_right, unshadowed


def right_rays(config: StereoCameraConfig, depth: np.ndarray, x: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
    """The rays from the right camera's centre to the left-camera hits of pixels (...) at ``depth``
    (...) (at depth 1 where none), ``x``, ``y`` (...) their lift factors (:func:`pixel_rays`):
    ``unit`` (..., 3) directions, ``dist`` (...) distances, ``u`` / ``v`` (...) the right image's
    column / row they pass through."""
    hit = np.isfinite(depth)
    z = np.where(hit, depth, 1.0).astype(np.float64)
    rel = np.stack(np.broadcast_arrays(x * z, y * z, z), axis=-1) - config.right_origin
    right = config.right
    u = right.fx * rel[..., 0] / rel[..., 2] + config.right_cx
    v = right.fy * rel[..., 1] / rel[..., 2] + right.cy
    dist = np.linalg.norm(rel, axis=-1)
    rel /= dist[..., None]
    return {"unit": rel, "dist": dist, "u": u, "v": v}


def surface_terms(
    config: StereoCameraConfig, depth: np.ndarray, instance: np.ndarray, normal: np.ndarray, unit: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """What the surface seen at pixels (...) gives each, from its ground truth (``depth``,
    ``instance`` (...), ``normal`` (..., 3)) and its ray's unit direction ``unit`` (..., 3):
    (not seen at a grazing angle (...) bool, the grey level (...) uint8 of :func:`_shade`)."""
    cos_view = np.abs(np.sum(unit * normal, axis=-1))
    not_grazing = cos_view > np.cos(np.deg2rad(config.grazing_limit_deg))
    return not_grazing, _shade(GroundTruthImage(depth, instance, normal), unit, config)


def simulate_stereo(
    geometry: SceneGeometry, config: StereoCameraConfig, gt: GroundTruthImage, rng: np.random.Generator
) -> StereoImage:
    """Turn a ground-truth render into what an Ensenso-like stereo camera measures."""
    from sim.render_reuse import reused_stereo_terms

    left = config.left
    hit = np.isfinite(gt.depth)
    rays = pixel_rays(left)
    terms = reused_stereo_terms(geometry, config, gt)
    if terms is None:  # every pixel's own
        in_right, unshadowed = _visible(geometry, config, gt.depth, rays)
        not_grazing, grey = surface_terms(config, gt.depth, gt.instance, gt.normal, rays["unit"])
    else:
        in_right, unshadowed, not_grazing, grey = (terms[k] for k in ("in_right", "unshadowed", "not_grazing", "grey"))
    holes = _random_holes(left.height, left.width, config, rng)
    valid = hit & in_right & unshadowed & not_grazing & ~holes

    fb = left.fx * config.baseline_m
    z_true = np.where(valid, gt.depth, 1.0).astype(np.float64)
    disparity = fb / z_true + rng.normal(0.0, config.disparity_noise_px, size=z_true.shape)
    disparity = np.round(disparity / config.disparity_step_px) * config.disparity_step_px
    z = np.where(valid, fb / disparity, 0.0).astype(np.float32)
    # 1/32 mm steps (far below the noise) keep the point-map TIFF compressible
    points = (np.round(lift_pixels(left, z) * 32000.0) / 32000.0).astype(np.float32)
    points[~valid] = np.nan
    z = np.where(valid, points[..., 2], 0.0).astype(np.float32)
    reasons = {
        "no_surface": int((~hit).sum()),
        "outside_right_image": int((hit & ~in_right).sum()),
        "stereo_shadow": int((hit & in_right & ~unshadowed).sum()),
        "grazing": int((hit & in_right & unshadowed & ~not_grazing).sum()),
        "holes": int((hit & in_right & unshadowed & not_grazing & holes).sum()),
    }
    return StereoImage(z, valid, points, grey, reasons)


def _random_holes(height: int, width: int, config: StereoCameraConfig, rng: np.random.Generator) -> np.ndarray:
    """(H, W) bool mask of small round holes, Poisson-many at uniform places."""
    n = int(rng.poisson(config.hole_rate * height * width / 1e6))
    mask = np.zeros((height, width), np.uint8)
    centres = np.stack([rng.integers(0, width, n), rng.integers(0, height, n)], axis=1)
    radii = rng.integers(config.hole_radius_px[0], config.hole_radius_px[1] + 1, n)
    for (x, y), r in zip(centres, radii, strict=True):  # a few dozen holes, not pixels
        cv2.circle(mask, (int(x), int(y)), int(r), 1, thickness=-1)
    return mask.astype(bool)


def _shade(gt: GroundTruthImage, rays: np.ndarray, config: StereoCameraConfig) -> np.ndarray:
    """(H, W) uint8 grey image: Lambertian shading lit from between the two cameras."""
    hit = np.isfinite(gt.depth)
    light = np.array([config.baseline_m / 2, 0.0, 0.0])
    X = rays * np.where(hit, gt.depth, 1.0)[..., None] / np.maximum(rays[..., 2:3], 1e-6)
    to_light = light - X
    to_light /= np.linalg.norm(to_light, axis=-1, keepdims=True)
    lambert = np.clip(np.abs(np.sum(to_light * gt.normal, axis=-1)), 0.0, 1.0)
    albedo = np.where(gt.instance >= 0, 0.85, 0.3)
    grey = 20 + 220 * albedo * lambert
    return np.where(hit, np.clip(grey, 0, 255), 0).astype(np.uint8)


def telecentric_top_view(
    points_camera: np.ndarray,
    valid: np.ndarray,
    T_world_camera: np.ndarray,
    centre_xy: tuple[float, float],
    size_m: tuple[float, float],
    pixel_size_m: float,
    height_m: float,
) -> tuple[np.ndarray, np.ndarray, TelecentricCamera, np.ndarray]:
    """An Ensenso-style ``RenderPointMap``: the measured point cloud seen straight from above.

    points_camera: (H, W, 3) stereo points (camera frame), valid: (H, W). The view looks down the
    world's -z from ``height_m`` over ``centre_xy`` and spans ``size_m`` (x, y) metres at
    ``pixel_size_m``. Each pixel keeps its highest point (a z-buffer); one-pixel gaps between
    points are closed from their neighbours, larger holes stay holes.
    Returns (depth (h, w) float32 metres below the view plane, 0 where none; valid (h, w);
    the telecentric camera; T_world_view (4, 4)).
    """
    w = int(np.ceil(size_m[0] / pixel_size_m))
    h = int(np.ceil(size_m[1] / pixel_size_m))
    camera = TelecentricCamera(w, h, pixel_size_m, (w - 1) / 2, (h - 1) / 2)
    T_world_view = np.eye(4)
    T_world_view[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_world_view[:3, 3] = (centre_xy[0], centre_xy[1], height_m)
    T_view_camera = np.linalg.inv(T_world_view) @ T_world_camera
    p = points_camera[valid].astype(np.float64) @ T_view_camera[:3, :3].T + T_view_camera[:3, 3]
    uv = np.rint(camera.project(p)).astype(np.int64)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    flat = uv[inside, 1] * w + uv[inside, 0]
    z = p[inside, 2]
    depth = np.full(h * w, np.inf)
    np.minimum.at(depth, flat, z)
    depth = depth.reshape(h, w).astype(np.float32)
    filled = cv2.erode(depth, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    gaps = ~np.isfinite(depth)
    neighbours = cv2.filter2D(
        (~gaps).astype(np.float32), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT
    )
    close = gaps & (neighbours >= 5)  # surrounded by points on most sides: a sampling gap, not a hole
    depth = np.where(close, filled, depth)
    ok = np.isfinite(depth)
    depth = np.round(np.where(ok, depth, 0.0) * 32000.0) / 32000.0  # 1/32 mm steps: compressible files
    return depth.astype(np.float32), ok, camera, T_world_view
