"""The approach pose vector: heatmap dot <-> 3D vector v <-> gripper pose.

Definitions (METHOD.md, the paper's Sec. III-B). For a grasp with centre ``P`` (camera frame,
metres) and unit closing (stroke) direction ``c``, the approach pose vector ``v`` starts at ``P``,
points opposite to the approach direction (back towards where the gripper comes from), is
perpendicular to ``c`` and has the fixed length ``L`` (``Gripper.approach_length_m``). Its tip
``P + v`` projected into the image (then into the crop) is the dot the CNN predicts.

Lifting a dot (pinhole): take the viewing ray through the dot's image pixel, the point ``Q`` on it
with ``|Q - P| = L`` nearer the camera (the camera-side root), ``v = Q - P``, then remove the
component along ``c`` and rescale to ``L``. When the ray misses the sphere of radius ``L`` about
``P`` (a dot far off the grasp) the point of the ray nearest ``P`` is used. Telecentric: the ray
is parallel to the view axis. Projection followed by lifting returns ``v`` exactly for every ``v``
perpendicular to ``c`` whose tip is the camera-side root (``v`` pointing back towards the camera
side of the sphere), which is every approach a gripper can take from above.

The gripper frame of ``T_camera_gripper`` (4x4, the pose of the gripper in the camera frame):
origin at the grasp centre ``P``; z = the approach direction ``-v / |v|`` (the way the fingers
move in); x = the closing direction ``c`` (made exactly perpendicular to z); y = z x x.

Euler angles (eqs. 4-9, corrected) are a boundary format only. They live in the view frame V:
x_V = x_camera, y_V = -y_camera, z_V = -z_camera (z_V points back at the camera, "up"), so
``v_V = Z(ψ_V) Y(θ) X(φ) [0, 0, |v|]`` with φ = θ = 0 the straight, 4-DoF approach. An image
angle ``angle_rad`` (``Candidates.angle_rad``, from +u towards +v) is the rotation
``ψ_V = -angle_rad`` about z_V. With ``v' = Z(ψ_V)^-1 v_V``: ``φ = arcsin(-v'_2 / |v|)``,
``θ = arcsin(v'_1 / (|v| cos φ))`` (computed as ``atan2(v'_1, v'_3)``, equal wherever the arcsin
form is defined).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from model.crops import apply_affines
from store.camera import Camera, TelecentricCamera
from store.errors import ConfigError, check_fields

#: the 4-DoF approach direction: straight along the camera's view axis (+z, into the scene)
VIEW_AXIS = np.array([0.0, 0.0, 1.0])


def _rows(name: str, array: np.ndarray, size: int) -> np.ndarray:
    a = np.asarray(array, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != size:
        raise ValueError(f"{name}: expected shape (N, {size}), got {a.shape}")
    return a


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)


def _check_length(length_m: float) -> float:
    if not np.isfinite(length_m) or length_m <= 0:
        raise ValueError(f"length_m: must be a positive number of metres, got {length_m!r}")
    return float(length_m)


# --- heatmap -> dot ------------------------------------------------------------------------------


def heatmap_peaks(heatmaps: np.ndarray, refine: bool = True) -> np.ndarray:
    """Peak of each heatmap in crop pixels.

    heatmaps: (N, S, S) or (N, 1, S, S) scores  ->  (N, 2) float64 crop pixels (u, v). With
    ``refine`` the integer argmax is refined by the score-weighted centroid of its 3x3 window
    (scores shifted so the window's minimum weighs zero).
    """
    h = np.asarray(heatmaps, dtype=np.float64)
    if h.ndim == 4 and h.shape[1] == 1:
        h = h[:, 0]
    if h.ndim != 3:
        raise ValueError(f"heatmaps: expected (N, S, S) or (N, 1, S, S), got {np.shape(heatmaps)}")
    n, rows, cols = h.shape
    if n == 0:
        return np.zeros((0, 2))
    flat = h.reshape(n, -1).argmax(axis=1)
    peak = np.stack([flat % cols, flat // cols], axis=1).astype(np.float64)
    if not refine:
        return peak
    offsets = np.array([-1, 0, 1])
    du, dv = np.meshgrid(offsets, offsets)  # (3, 3) each
    uu = np.clip(peak[:, 0, None, None].astype(int) + du, 0, cols - 1)
    vv = np.clip(peak[:, 1, None, None].astype(int) + dv, 0, rows - 1)
    window = h[np.arange(n)[:, None, None], vv, uu]  # (N, 3, 3)
    weight = window - window.reshape(n, -1).min(axis=1)[:, None, None]
    total = weight.reshape(n, -1).sum(axis=1)
    safe = np.where(total > 0, total, 1.0)
    centroid = np.stack([(weight * uu).reshape(n, -1).sum(1) / safe, (weight * vv).reshape(n, -1).sum(1) / safe], 1)
    return np.where(total[:, None] > 0, centroid, peak)


#: how a heatmap is read back into a dot (stored with a model, :attr:`ApproachConfig.decode`):
#: the argmax refined by its 3x3 centroid (maps of the per-pixel focal loss; every checkpoint
#: stored without the field) ...
PEAK = "peak"
#: ... or the per-axis median of the spatial softmax (maps of :func:`model.loss.heatmap_softmax_loss`)
MEDIAN = "median"
DECODES = (PEAK, MEDIAN)


def heatmap_probabilities(logits: np.ndarray, decode: str) -> np.ndarray:
    """(N, S, S) decoder logits -> (N, S, S) float32 probabilities as ``decode`` reads them:
    per-pixel sigmoids for :data:`PEAK`, one spatial softmax per map (summing to 1) for :data:`MEDIAN`."""
    z = np.asarray(logits, dtype=np.float64)
    if decode == MEDIAN:
        if z.size == 0:
            return z.astype(np.float32)
        flat = z.reshape(len(z), -1)
        e = np.exp(flat - flat.max(axis=1, keepdims=True))
        return (e / e.sum(axis=1, keepdims=True)).reshape(z.shape).astype(np.float32)
    if decode == PEAK:
        return (1.0 / (1.0 + np.exp(-z))).astype(np.float32)
    raise ValueError(f"decode: expected one of {DECODES}, got {decode!r}")


def heatmap_medians(probabilities: np.ndarray) -> np.ndarray:
    """Per-axis median of each map, read as a distribution over the crop's pixels.

    probabilities: (N, S, S) non-negative (normalised per map here)  ->  (N, 2) float64 crop
    pixels (u, v), sub-pixel: pixel k covers [k - 0.5, k + 0.5] and the median is interpolated
    linearly inside the pixel where the marginal's cumulative sum reaches one half. A single
    peak gives its place; two peaks on either side of the centre give the side with more than
    half of the mass (or a point between them when neither has), which minimises the expected
    absolute offset along each axis.
    """
    p = np.asarray(probabilities, dtype=np.float64)
    if p.ndim != 3:
        raise ValueError(f"probabilities: expected (N, S, S), got {p.shape}")
    n = len(p)
    if n == 0:
        return np.zeros((0, 2))
    p = p / np.maximum(p.reshape(n, -1).sum(axis=1), 1e-300)[:, None, None]
    rows = np.arange(n)
    out = []
    for marginal in (p.sum(axis=1), p.sum(axis=2)):  # (N, S) over columns (u), over rows (v)
        cdf = np.cumsum(marginal, axis=1)
        k = np.clip((cdf < 0.5).sum(axis=1), 0, p.shape[1] - 1)
        below = np.where(k > 0, cdf[rows, np.maximum(k - 1, 0)], 0.0)
        share = (0.5 - below) / np.maximum(cdf[rows, k] - below, 1e-300)
        out.append(k - 0.5 + np.clip(share, 0.0, 1.0))
    return np.stack(out, axis=1)


def decode_dots(probabilities: np.ndarray, decode: str) -> np.ndarray:
    """(N, S, S) maps of :func:`heatmap_probabilities` -> (N, 2) crop pixels of the dots."""
    if decode == MEDIAN:
        return heatmap_medians(probabilities)
    if decode == PEAK:
        return heatmap_peaks(probabilities)
    raise ValueError(f"decode: expected one of {DECODES}, got {decode!r}")


# --- dot <-> vector ------------------------------------------------------------------------------


def remove_stroke_component(v: np.ndarray, closing: np.ndarray, center_m: np.ndarray, length_m: float) -> np.ndarray:
    """``v`` minus its component along the unit ``closing`` direction, rescaled to ``length_m``.

    v, closing, center_m: (N, 3). Where ``v`` is (nearly) parallel to ``closing`` the direction
    back towards the camera (``-P``) made perpendicular to ``closing`` is used instead.
    """
    c = _unit(closing)
    out = v - np.sum(v * c, axis=1, keepdims=True) * c
    norm = np.linalg.norm(out, axis=1)
    degenerate = norm < 1e-9 * np.maximum(np.linalg.norm(v, axis=1), 1e-12)
    if np.any(degenerate):
        back = -center_m[degenerate]
        back = back - np.sum(back * c[degenerate], axis=1, keepdims=True) * c[degenerate]
        out[degenerate] = back
    return _unit(out) * length_m


def lift_dot(
    dot_uv: np.ndarray, center_m: np.ndarray, closing: np.ndarray, camera: Camera, length_m: float
) -> np.ndarray:
    """Approach vectors from their dots.

    dot_uv: (N, 2) image pixels of the dots; center_m: (N, 3) grasp centres P (camera frame, m);
    closing: (N, 3) closing directions (any length); length_m: L.  ->  v: (N, 3) metres,
    perpendicular to ``closing``, of length L.
    """
    L = _check_length(length_m)
    uv = _rows("dot_uv", dot_uv, 2)
    P = _rows("center_m", center_m, 3)
    c = _rows("closing", closing, 3)
    origins, directions = camera.rays(uv)
    delta = P - origins
    b = np.sum(directions * delta, axis=1)  # ray parameter of the point nearest P
    disc = b**2 - (np.sum(delta**2, axis=1) - L**2)
    root = np.sqrt(np.maximum(disc, 0.0))
    t_near = b - root
    t = np.where(disc >= 0, np.where(t_near >= 0, t_near, b + root), b)
    if isinstance(camera, TelecentricCamera):
        t = np.where(disc >= 0, t_near, b)  # the ray starts on z = 0: the camera side is the smaller t
    Q = origins + t[:, None] * directions
    return remove_stroke_component(Q - P, c, P, L)


def project_approach(v: np.ndarray, center_m: np.ndarray, camera: Camera) -> np.ndarray:
    """Dots of approach vectors: (N, 3) v, (N, 3) P  ->  (N, 2) image pixels of the tip P + v."""
    return camera.project(_rows("center_m", center_m, 3) + _rows("v", v, 3))


def approach_dot_in_crop(v: np.ndarray, center_m: np.ndarray, camera: Camera, image_to_crop: np.ndarray) -> np.ndarray:
    """Crop pixels (N, 2) of the dots of approach vectors ``v`` (N, 3) (stage-2 labels).

    image_to_crop: (N, 2, 3), e.g. ``Crops.image_to_crop``.
    """
    return apply_affines(image_to_crop, project_approach(v, center_m, camera))


def approach_from_crop_dot(
    dot_crop: np.ndarray,
    crop_to_image: np.ndarray,
    center_m: np.ndarray,
    closing: np.ndarray,
    camera: Camera,
    length_m: float,
) -> np.ndarray:
    """Approach vectors (N, 3) from dots in crop pixels (N, 2), e.g. :func:`heatmap_peaks` output."""
    return lift_dot(apply_affines(crop_to_image, dot_crop), center_m, closing, camera, length_m)


def clamp_tilt(v: np.ndarray, closing: np.ndarray, max_tilt_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Approach vectors turned towards the view axis until their approach is at most ``max_tilt_rad`` from it.

    v: (N, 3) approach pose vectors (grasp centre -> tip, the approach direction is ``-v/|v|``),
    perpendicular to the unit ``closing`` (N, 3). Each is turned on the plane perpendicular to its
    closing direction, keeping its length; an approach from behind (moving towards the camera) ends
    on the limit too. Where even the least tilted direction on that plane is beyond the limit, the
    least tilted one is used. Returns ((N, 3) vectors, (N,) bool: changed).
    """
    v = np.asarray(v, np.float64).reshape(-1, 3)
    c = np.asarray(closing, np.float64).reshape(-1, 3)
    c = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-12)
    length = np.linalg.norm(v, axis=1)
    z = np.array([0.0, 0.0, 1.0])
    a0 = z - c[:, 2:3] * c  # the view axis on the plane perpendicular to the stroke
    a0_norm = np.linalg.norm(a0, axis=1)
    a0 = a0 / np.maximum(a0_norm[:, None], 1e-12)
    b = np.cross(c, a0)
    a = -v / np.maximum(length[:, None], 1e-12)
    t = np.arctan2(np.sum(a * b, axis=1), np.sum(a * a0, axis=1))  # angle from a0 on that plane
    cos_tilt0 = np.clip(a0[:, 2], 1e-12, 1.0)  # cos(tilt) = cos(t) cos(tilt0)
    t_max = np.arccos(np.clip(math.cos(max_tilt_rad) / cos_tilt0, -1.0, 1.0))
    changed = (np.abs(t) > t_max + 1e-12) & (a0_norm > 1e-9)
    t_new = np.where(changed, np.sign(t) * t_max, t)
    a_new = np.cos(t_new)[:, None] * a0 + np.sin(t_new)[:, None] * b
    out = np.where(changed[:, None], -a_new * length[:, None], v)
    return out, changed


# --- the approach representation (versioned, stored with a model) -----------------------------------

#: the dot of checkpoints written before the representation was stored: the tip ``P + v`` projected
#: through the camera, lifted by :func:`lift_dot` (depends on where the grasp lies in the image)
PERSPECTIVE = "perspective"
#: the paper's eqs. (6)-(9): the dot is the orthographic projection of v in the rotated crop frame
CROP_ORTHOGRAPHIC = "crop-orthographic"


@dataclass(frozen=True)
class ApproachConfig:
    """What the pose decoder's dot means; stored with every checkpoint (``model.json`` ``approach``).

    representation: :data:`PERSPECTIVE` (version 1, every checkpoint without the field) or
        :data:`CROP_ORTHOGRAPHIC` (version 2).
    px_per_m: crop pixels per metre of v's offset in the crop plane (crop-orthographic).
    max_tilt_deg: the largest tilt a lifted approach may have (crop-orthographic); with
        :meth:`for_crop` every tilt up to it keeps the dot inside the crop.
    decode: how the decoder's map is read back into a dot, :data:`PEAK` (every checkpoint
        stored without the field) or :data:`MEDIAN` (a model trained with the softmax loss); a
        property of the model, not of a dataset's targets (left out of :meth:`to_dict` when PEAK).

    Crop-orthographic: with the crop's axes in the camera frame, ``e1 = (cos ψ, sin ψ, 0)`` (the
    crop's +x, the closing direction's image angle ψ), ``e2 = (-sin ψ, cos ψ, 0)`` (crop +y) and
    ``e3 = (0, 0, 1)``, ``v' = Z(ψ)^-1 v = (v.e1, v.e2, v.e3)`` and the dot is
    ``c0 + px_per_m * (v'_1, v'_2)``, ``c0 = ((S - 1) / 2, (S - 1) / 2)``: no camera, no image
    position, so the same local geometry gives the same dot anywhere in the image.
    """

    representation: str = PERSPECTIVE
    px_per_m: float | None = None
    max_tilt_deg: float | None = None
    decode: str = PEAK

    def __post_init__(self) -> None:
        if self.representation not in (PERSPECTIVE, CROP_ORTHOGRAPHIC):
            raise ConfigError(
                f"approach: representation must be {PERSPECTIVE!r} or {CROP_ORTHOGRAPHIC!r}, got {self.representation!r}"
            )
        if self.representation == CROP_ORTHOGRAPHIC:
            for name in ("px_per_m", "max_tilt_deg"):
                value = getattr(self, name)
                if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                    raise ConfigError(f"approach: {name} must be a number for {CROP_ORTHOGRAPHIC}, got {value!r}")
            if self.px_per_m is not None and self.px_per_m <= 0:
                raise ConfigError(f"approach: px_per_m must be positive, got {self.px_per_m!r}")
            if self.max_tilt_deg is not None and not 0 < self.max_tilt_deg < 90:
                raise ConfigError(f"approach: max_tilt_deg must lie in (0, 90), got {self.max_tilt_deg!r}")
        if self.decode not in DECODES:
            raise ConfigError(f"approach: decode must be one of {', '.join(DECODES)}, got {self.decode!r}")

    @property
    def version(self) -> int:
        return 1 if self.representation == PERSPECTIVE else 2

    @classmethod
    def for_crop(
        cls, crop_size: int, length_m: float, max_tilt_deg: float = 60.0, margin_px: float = 1.5
    ) -> ApproachConfig:
        """The crop-orthographic dot scaled so an approach tilted ``max_tilt_deg`` lands ``margin_px``
        inside the crop's edge (its offset is ``L sin(tilt)``)."""
        half = (crop_size - 1) / 2 - margin_px
        if half <= 0:
            raise ConfigError(f"approach: crop of {crop_size} px has no room for the dot")
        scale = half / (_check_length(length_m) * math.sin(math.radians(max_tilt_deg)))
        return cls(CROP_ORTHOGRAPHIC, px_per_m=float(scale), max_tilt_deg=float(max_tilt_deg))

    def to_dict(self) -> dict[str, Any]:
        d = {"version": self.version, **asdict(self)}
        if self.decode == PEAK:
            del d["decode"]  # the JSON of models and datasets written before the field, unchanged
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> ApproachConfig:
        """Inverse of :meth:`to_dict`; None (a checkpoint or dataset from before the field) is version 1."""
        if data is None:
            return cls()
        data = dict(data)
        version = data.pop("version", None)
        check_fields(data, cls, "approach")
        config = cls(**data)
        if version is not None and version != config.version:
            raise ConfigError(f"approach: version {version!r} does not match representation {config.representation!r}")
        return config


def _crop_axes(angle_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    psi = np.asarray(angle_rad, dtype=np.float64).reshape(-1)
    e1 = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=1)
    e2 = np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=1)
    return e1, e2


def orthographic_dot(v: np.ndarray, angle_rad: np.ndarray, config: ApproachConfig, crop_size: int) -> np.ndarray:
    """Crop pixels (N, 2) of approach vectors v (N, 3) (camera frame) for crops at image angles (N,)
    (crop-orthographic, :class:`ApproachConfig`); sub-pixel."""
    assert config.px_per_m is not None
    vv = _rows("v", v, 3)
    e1, e2 = _crop_axes(angle_rad)
    c0 = (crop_size - 1) / 2.0
    return c0 + config.px_per_m * np.stack([np.sum(vv * e1, axis=1), np.sum(vv * e2, axis=1)], axis=1)


def lift_orthographic_dot(
    dot_crop: np.ndarray,
    angle_rad: np.ndarray,
    closing: np.ndarray,
    config: ApproachConfig,
    crop_size: int,
    length_m: float,
) -> np.ndarray:
    """Approach vectors v (N, 3) (camera frame, length L) from crop-orthographic dots (N, 2).

    Analytic: ``(v'_1, v'_2)`` from the dot's offset, ``v'_3 = -sqrt(L^2 - v'_1^2 - v'_2^2)``
    (towards the camera; an offset beyond L is shortened to L first), then the component along
    the stroke ``closing`` (N, 3) removed (length L again), and the tilt limited to
    ``max_tilt_deg`` (:func:`clamp_tilt`), which also turns an approach from behind the surface
    (moving towards the camera) back: the approach always moves away from the camera.
    """
    assert config.px_per_m is not None and config.max_tilt_deg is not None
    L = _check_length(length_m)
    dot = _rows("dot_crop", dot_crop, 2)
    c = _unit(_rows("closing", closing, 3))
    c0 = (crop_size - 1) / 2.0
    planar = (dot - c0) / config.px_per_m
    norm = np.linalg.norm(planar, axis=1, keepdims=True)
    planar = planar * np.minimum(1.0, L / np.maximum(norm, 1e-300))
    e1, e2 = _crop_axes(angle_rad)
    up = -np.sqrt(np.maximum(L**2 - np.sum(planar**2, axis=1), 0.0))
    v = planar[:, :1] * e1 + planar[:, 1:] * e2 + up[:, None] * np.array([0.0, 0.0, 1.0])
    v = v - np.sum(v * c, axis=1, keepdims=True) * c
    toward_camera = np.array([0.0, 0.0, -1.0])
    flat = np.linalg.norm(v, axis=1) < 1e-9 * L
    if np.any(flat):  # along the stroke: the view axis made perpendicular to it
        fallback = toward_camera - c[flat, 2:3] * c[flat]
        v[flat] = fallback
    v = _unit(v) * L
    v, _ = clamp_tilt(v, c, math.radians(config.max_tilt_deg))  # also turns an approach from behind back
    return v


# --- vector -> pose ------------------------------------------------------------------------------


def gripper_poses(center_m: np.ndarray, closing: np.ndarray, v: np.ndarray) -> np.ndarray:
    """T_camera_gripper: (N, 4, 4) float64 from centres P (N, 3), closing (N, 3) and v (N, 3).

    Gripper frame: origin P, z = -v/|v| (approach direction), x = closing made perpendicular
    to z, y = z x x (right-handed).
    """
    P = _rows("center_m", center_m, 3)
    z = -_unit(_rows("v", v, 3))
    c = _rows("closing", closing, 3)
    x = c - np.sum(c * z, axis=1, keepdims=True) * z
    bad = np.linalg.norm(x, axis=1) < 1e-9
    if np.any(bad):  # closing along the approach: any x perpendicular to z
        helper = np.where(np.abs(z[bad, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        x[bad] = np.cross(np.cross(z[bad], helper), z[bad])
    x = _unit(x)
    y = np.cross(z, x)
    T = np.zeros((len(P), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, P
    T[:, 3, 3] = 1.0
    return T


def four_dof_approach(n: int, length_m: float) -> np.ndarray:
    """(N, 3) approach vectors straight back along the view axis: ``[0, 0, -L]``."""
    v = np.zeros((n, 3))
    v[:, 2] = -_check_length(length_m)
    return v


def closing_from_angle(angle_rad: np.ndarray) -> np.ndarray:
    """(N, 3) closing directions ``(cos ψ, sin ψ, 0)`` (camera frame) of image angles ψ (N,)."""
    psi = np.asarray(angle_rad, dtype=np.float64).reshape(-1)
    return np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=1)


def four_dof_poses(center_m: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """The 4-DoF baseline: (N, 4, 4) T_camera_gripper approaching straight along the camera's +z
    (:data:`VIEW_AXIS`): a rotation about the view axis only.

    center_m: (N, 3); closing: (N, 3) closing directions (e.g. ``Candidates.closing_m``, or
    :func:`closing_from_angle` of the image angles), made perpendicular to the view axis.
    """
    P = _rows("center_m", np.asarray(center_m).reshape(-1, 3), 3)
    return gripper_poses(P, _rows("closing", np.asarray(closing).reshape(-1, 3), 3), four_dof_approach(len(P), 1.0))


def six_dof_poses(center_m: np.ndarray, closing: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_camera_gripper from approach pose vectors ``v`` (N, 3) (centre -> tip, opposite
    to the approach); rows whose ``v`` is NaN (no prediction) get the 4-DoF pose."""
    v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    v = np.where(np.isfinite(v).all(axis=1, keepdims=True), v, -VIEW_AXIS)
    P = _rows("center_m", np.asarray(center_m).reshape(-1, 3), 3)
    return gripper_poses(P, _rows("closing", np.asarray(closing).reshape(-1, 3), 3), v)


# --- Euler angles (boundary format) --------------------------------------------------------------

_CAMERA_TO_VIEW = np.diag([1.0, -1.0, -1.0])  # x_V = x, y_V = -y, z_V = -z (its own inverse)


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*np.shape(a), 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def euler_from_approach(v: np.ndarray, angle_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's Euler angles of approach vectors.

    v: (N, 3) camera frame; angle_rad: (N,) the rectangle's image angle.  ->  (ψ_V, θ, φ), each
    (N,) radians, with ``v_V = Z(ψ_V) Y(θ) X(φ) [0, 0, |v|]`` in the view frame V (module doc).
    """
    v_cam = _rows("v", v, 3)
    psi_v = -np.asarray(angle_rad, dtype=np.float64).reshape(-1)
    v_view = v_cam @ _CAMERA_TO_VIEW.T
    v_prime = np.einsum("nji,nj->ni", _rot_z(psi_v), v_view)  # Z(ψ)^-1 v = Z(ψ)^T v
    length = np.linalg.norm(v_cam, axis=1)
    phi = np.arcsin(np.clip(-v_prime[:, 1] / np.maximum(length, 1e-300), -1.0, 1.0))
    theta = np.arctan2(v_prime[:, 0], v_prime[:, 2])
    return psi_v, theta, phi


def approach_from_euler(psi_v: np.ndarray, theta: np.ndarray, phi: np.ndarray, length_m: float) -> np.ndarray:
    """Inverse of :func:`euler_from_approach`: (N,) ψ_V, θ, φ and L  ->  v: (N, 3) camera frame."""
    L = _check_length(length_m)
    psi_v, theta, phi = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (psi_v, theta, phi))
    v_prime = np.stack([np.cos(phi) * np.sin(theta), -np.sin(phi), np.cos(phi) * np.cos(theta)], axis=1) * L
    v_view = np.einsum("nij,nj->ni", _rot_z(psi_v), v_prime)
    return v_view @ _CAMERA_TO_VIEW.T
