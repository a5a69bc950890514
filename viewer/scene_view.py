"""The scene itself: the point cloud (by intensity or depth), the camera, the bin around it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser

from store.scene import Scene
from viewer.config import DEFAULT_MAX_POINTS
from viewer.frames import display_pose, turbo, wxyz_position
from viewer.state import MUTED_DEPTH


@dataclass(frozen=True)
class CloudSample:
    """The points sent to the browser: camera-frame (M, 3) float32, colours (M, 3) uint8.

    stride: drawable pixels per sent point (rounded up); hidden: valid pixels not drawn because
    ``hide`` said so (stray depth).
    """

    points: np.ndarray
    colors: np.ndarray
    stride: int
    hidden: int = 0


def sample_cloud(
    scene: Scene,
    point_map: np.ndarray,
    color_by: str,
    max_points: int | None,
    hide: np.ndarray | None = None,
) -> CloudSample:
    """At most ``max_points`` valid points, evenly spread over the valid pixels in row-major order.

    point_map: (H, W, 3) float32 camera frame, NaN where invalid; color_by: one of
    :data:`viewer.state.CLOUD_COLORS` (intensity falls back to depth when the scene has none);
    max_points: ``None`` = every point.
    hide: (H, W) bool pixels not to draw (stray depth far outside the working volume), or None.
    """
    drawn = scene.valid if hide is None else scene.valid & ~hide
    hidden = 0 if hide is None else int(np.count_nonzero(scene.valid & hide))
    flat = np.flatnonzero(drawn.reshape(-1))
    n = len(flat)
    if max_points is not None and n > max_points:
        flat = flat[np.linspace(0, n - 1, max_points).astype(np.int64)]
    points = point_map.reshape(-1, 3)[flat]
    if color_by == "intensity" and scene.intensity is not None:
        img = scene.intensity.reshape(len(scene.valid.reshape(-1)), -1)[flat]
        colors = _stretch(np.repeat(img[:, :1], 3, axis=1) if img.shape[1] == 1 else img[:, :3])
    elif color_by == MUTED_DEPTH:
        colors = muted_depth_colors(depth_ranks(points[:, 2]))
    else:
        colors = turbo(depth_ranks(points[:, 2]))
    stride = int(np.ceil(n / max(len(flat), 1)))
    return CloudSample(points.astype(np.float32), np.ascontiguousarray(colors, dtype=np.uint8), stride, hidden)


def muted_depth_colors(ranks: np.ndarray, hue: float = 0.15) -> np.ndarray:
    """(N,) depth ranks in [0, 1] (near = 0) -> (N, 3) uint8: a dark grey, lighter near (140) than
    far (50), with ``hue`` of the turbo colour mixed in, so the bright, saturated label colours
    stand out on it."""
    grey = (140.0 - 90.0 * np.asarray(ranks, np.float64))[:, None]
    return (hue * turbo(ranks).astype(np.float64) + (1.0 - hue) * grey).astype(np.uint8)


def depth_ranks(z: np.ndarray, bins: int = 1024) -> np.ndarray:
    """(N,) depths -> (N,) in [0, 1] by histogram equalisation (near = 0), so parts, bin and floor
    each get a share of the colour map whatever their depth spread."""
    if len(z) == 0:
        return np.zeros(0)
    lo, hi = np.percentile(z, [0.1, 99.9])
    hist, edges = np.histogram(np.clip(z, lo, hi), bins=bins, range=(lo, max(hi, lo + 1e-6)))
    cdf = np.cumsum(hist) / max(hist.sum(), 1)
    return np.interp(z, edges[1:], cdf)


def _stretch(colors: np.ndarray) -> np.ndarray:
    """Contrast stretch of grey or RGB uint8 values to the 1-99 % range (dark Ensenso images)."""
    c = colors.astype(np.float32)
    lo, hi = np.percentile(c, [1, 99]) if len(c) else (0.0, 255.0)
    return np.clip((c - lo) * (255.0 / max(hi - lo, 1.0)), 0, 255).astype(np.uint8)


class SceneView:
    """Owns ``{root}`` (the camera-frame node everything else hangs under), the cloud and the frustum."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, root: str = "/bin") -> None:
        self.api = target.scene
        self.root = root
        self.frame = self.api.add_frame(root, show_axes=False)
        self.cloud: viser.PointCloudHandle | None = None
        self.frustum: viser.CameraFrustumHandle | None = None
        self.T_world_camera = np.eye(4)
        self.sample: CloudSample | None = None

    def show(
        self,
        scene: Scene,
        point_map: np.ndarray,
        color_by: str = "intensity",
        max_points: int | None = DEFAULT_MAX_POINTS,
        hide: np.ndarray | None = None,
    ) -> CloudSample:
        """Draw ``scene`` (without the pixels ``hide``, (H, W) bool, when given); replaces whatever
        scene was shown."""
        self.T_world_camera = display_pose(scene.T_world_camera)
        wxyz, position = wxyz_position(self.T_world_camera)
        self.frame.wxyz, self.frame.position = wxyz, position
        self.sample = sample_cloud(scene, point_map, color_by, max_points, hide)
        centre = np.nanmedian(self.sample.points, axis=0) if len(self.sample.points) else np.zeros(3)
        spacing = _point_spacing(scene, float(centre[2]), self.sample.stride)
        self.cloud = self.api.add_point_cloud(
            f"{self.root}/cloud",
            points=self.sample.points - centre.astype(np.float32),  # float16 keeps mm near the origin
            colors=self.sample.colors,
            point_size=spacing * 1.6,
            point_shape="square",
            precision="float16",
            point_shading="flat",
            position=centre,
        )
        self.frustum = self._add_frustum(scene, float(centre[2]))
        return self.sample

    def _add_frustum(self, scene: Scene, depth: float) -> viser.CameraFrustumHandle:
        cam = scene.camera
        fov = 2 * np.arctan2(cam.height / 2, getattr(cam, "fy", cam.height / 2 / np.tan(0.3)))
        return self.api.add_camera_frustum(
            f"{self.root}/camera",
            fov=float(fov),
            aspect=cam.width / cam.height,
            scale=0.05 * max(depth, 0.2),
            color=(120, 120, 140),
            thickness=1.5,
            thickness_units="screen",
        )

    def viewpoint(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, look_at) in the world for the shown scene (see :func:`scene_viewpoint`)."""
        return scene_viewpoint(self.T_world_camera, self.centre_world())

    def centre_world(self) -> np.ndarray:
        """(3,) world position of the middle of the shown cloud."""
        if self.cloud is None:
            return np.zeros(3)
        return self.T_world_camera[:3, :3] @ np.asarray(self.cloud.position) + self.T_world_camera[:3, 3]

    def remove(self) -> None:
        for handle in (self.cloud, self.frustum):
            if handle is not None:
                handle.remove()
        self.cloud = self.frustum = None


def scene_viewpoint(T_world_display: np.ndarray, centre_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at): from the sensor's side of the scene, moved a little towards the image's
    bottom edge so the image's top lies far away, as in the depth image."""
    T = np.asarray(T_world_display, dtype=np.float64)
    look_at = np.asarray(centre_world, dtype=np.float64)
    dist = float(np.linalg.norm(look_at - T[:3, 3]))
    position = T[:3, 3] + T[:3, :3] @ np.array([0.0, 0.35 * dist, 0.0])
    return position, look_at


def scene_centre(scene: Scene, point_map: np.ndarray) -> np.ndarray:
    """(3,) camera-frame median of the valid points (zeros for an empty scene)."""
    pts = point_map[scene.valid]
    return np.median(pts, axis=0) if len(pts) else np.zeros(3)


def _point_spacing(scene: Scene, depth: float, stride: int) -> float:
    """Metres between neighbouring sent points at ``depth`` (for the point size)."""
    size = float(np.asarray(scene.camera.pixel_size_at(np.array([max(depth, 1e-3)])))[0])
    return max(size * np.sqrt(stride), 1e-4)
