"""Grasp images: depth crops centred on a grasp and rotated so its rectangle is horizontal.

Geometry of a crop (``S = CropConfig.size_px``): crop pixel ``(i, j)`` (column, row, same
convention as image pixels, :mod:`store.camera`) maps to the image pixel

    image = centre_uv + s * R(ψ) @ (crop - c0),        c0 = ((S - 1) / 2, (S - 1) / 2)

with ``R(ψ)`` the rotation by the rectangle angle ψ (``Candidates.angle_rad``) and ``s`` image
pixels per crop pixel. So the crop's +x axis is the closing direction (contact 1 -> contact 2),
its centre is the grasp centre's pixel, and no crop is mirrored. ``s`` comes from the scale:

- ``scale="metric"``: the crop spans ``extent`` metres at the grasp centre's depth,
  ``s = (extent / S) / camera.pixel_size_at(z_centre)`` (pinhole: z / fx; telecentric: fixed).
  Objects look the same size in every crop whatever their distance: use it for a homogeneous heap.
- ``scale="pixel"``: the crop spans ``extent`` image pixels, ``s = extent / S``.

Depth normalisation (the pixel values the CNN sees): the height above the grasp centre,

    value = clip((z_centre - z) / depth_range_m, -1, 1)

so 0 is the grasp centre's depth, +1 is ``depth_range_m`` (or more) nearer the camera (e.g. a
neighbour lying on top), -1 is that much (or more) farther (the bin floor). Depth is resampled
bilinearly; a crop pixel whose interpolation touches a hole (or lies outside the image) gets
``invalid_value``: holes are never smeared into made-up depth. ``CropConfig.to_dict`` is stored with every model checkpoint.

Two encodings (``CropConfig.encoding``):

- ``"height"`` (version 1, every checkpoint written before the field): one channel, holes at
  ``invalid_value`` (-1 then: a stereo shadow reads "as far down as the bin floor").
- ``"height+validity"`` (version 2): channel 0 the height as above (holes at ``invalid_value``,
  0 for the models trained on it: "no information", not "far below"), channel 1 the share of valid
  depth under the crop pixel, in [0, 1] (0 outside the image), so the network tells a hole from
  free space.

Area filtering (``CropConfig.antialias``): a crop pixel covers ``s`` x ``s`` image pixels (``s``
about 4-5 for a 48 px crop of 0.12 m at 0.55 m on the N35); bilinear sampling alone reads one
2 x 2 neighbourhood of them (aliasing stereo noise into the crop). With ``antialias`` the depth is
first averaged over valid pixels in a ``round(s)`` box (the validity channel is the box's valid
share), then sampled bilinearly; candidates are grouped by their box size, so one box filter of
the image serves a group.
"""

from __future__ import annotations

import threading
from dataclasses import asdict, dataclass
from typing import Any, Literal, Protocol

import cv2
import numpy as np

from store.camera import Camera
from store.errors import ConfigError, check_fields
from store.scene import Scene

Scale = Literal["metric", "pixel"]
Encoding = Literal["height", "height+validity"]
ENCODINGS: tuple[str, ...] = ("height", "height+validity")
Method = Literal["remap", "grid_sample", "warp_affine"]
_CV_MAX_ROWS = 32767


#: What a metric crop spans, in multiples of the gripper's largest opening (:func:`gripper_crop_extent`).
#: Training crops (``binpick dataset``, ``binpick retrain --scratch``, ``bench/sim.py``,
#: ``bench/retrain.py``): twice the opening, so that approach dots tilted by up to about 30 degrees
#: fall inside the crop (the stage-2 label is a dot in the crop).
TRAINING_CROP_MARGIN = 2.0
#: :meth:`CropConfig.for_gripper`'s default: the app's crops where no model gives one (the sampler
#: stand-in's view crops, the Model tab's retrain from scratch), ``bench/sample.py``'s timings.
APP_CROP_MARGIN = 1.5


def gripper_crop_extent(opening_max_m: float, margin: float = TRAINING_CROP_MARGIN) -> float:
    """Metres a metric crop spans at the grasp centre: ``margin`` x the gripper's largest opening
    (``opening_max_m``, metres); by default the training crops' :data:`TRAINING_CROP_MARGIN`."""
    return float(margin * opening_max_m)


@dataclass(frozen=True)
class CropConfig:
    """How grasp images are cut out and normalised; validated, serialisable (stored with a model).

    size_px: S, the crop is S x S pixels.
    extent: what the crop spans across: metres at the grasp centre's depth (``scale="metric"``)
        or image pixels (``scale="pixel"``).
    scale: ``"metric"`` or ``"pixel"`` (see the module docstring).
    depth_range_m: the height above / below the grasp centre that maps to +1 / -1.
    invalid_value: the height value of pixels without valid depth (holes, outside the image); -1
        (version 1) reads "nothing measured here, as far as the bin floor".
    encoding: ``"height"`` (one channel) or ``"height+validity"`` (a second channel: the valid
        share of depth under each crop pixel); see the module docstring.
    antialias: average depth over the image pixels a crop pixel covers before sampling.

    The defaults of ``encoding`` and ``antialias`` are version 1's, so a checkpoint stored without
    them reads as it was trained; :meth:`version2` is what new datasets and models use.
    """

    size_px: int
    extent: float
    scale: Scale = "metric"
    depth_range_m: float = 0.05
    invalid_value: float = -1.0
    encoding: Encoding = "height"
    antialias: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.size_px, bool) or not isinstance(self.size_px, int) or not 8 <= self.size_px <= 1024:
            raise ConfigError(f"crop: size_px must be an integer in [8, 1024], got {self.size_px!r}")
        if self.scale not in ("metric", "pixel"):
            raise ConfigError(f"crop: scale must be 'metric' or 'pixel', got {self.scale!r}")
        _positive("extent", self.extent)
        _positive("depth_range_m", self.depth_range_m)
        if not isinstance(self.invalid_value, int | float) or not np.isfinite(self.invalid_value):
            raise ConfigError(f"crop: invalid_value must be a finite number, got {self.invalid_value!r}")
        if self.encoding not in ENCODINGS:
            raise ConfigError(f"crop: encoding must be one of {', '.join(ENCODINGS)}, got {self.encoding!r}")
        if not isinstance(self.antialias, bool):
            raise ConfigError(f"crop: antialias must be true or false, got {self.antialias!r}")

    @property
    def channels(self) -> int:
        """Input channels of the crops: 1 (height) or 2 (height, validity)."""
        return 2 if self.encoding == "height+validity" else 1

    @classmethod
    def version2(cls, size_px: int, extent: float, **kwargs: Any) -> CropConfig:
        """A metric crop of the second encoding: height with holes at 0, a validity channel, area filtered."""
        values: dict[str, Any] = {
            "scale": "metric",
            "invalid_value": 0.0,
            "encoding": "height+validity",
            "antialias": True,
        }
        return cls(size_px=size_px, extent=float(extent), **{**values, **kwargs})

    @classmethod
    def for_gripper(
        cls, opening_max_m: float, size_px: int = 64, margin: float = APP_CROP_MARGIN, **kwargs: Any
    ) -> CropConfig:
        """A metric crop spanning ``margin`` times the gripper's largest opening (:func:`gripper_crop_extent`)."""
        return cls(size_px=size_px, extent=gripper_crop_extent(opening_max_m, margin), scale="metric", **kwargs)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CropConfig:
        """Inverse of :meth:`to_dict`; unknown or missing keys raise :class:`ConfigError`."""
        check_fields(data, cls, "crop")
        for key in ("size_px", "extent"):
            if key not in data:
                raise ConfigError(f"crop: missing field {key}")
        return cls(**data)


def _positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) or value <= 0:
        raise ConfigError(f"crop: {name} must be a positive number, got {value!r}")


class GraspLike(Protocol):
    """Anything with grasp centres and angles: ``Candidates`` or ``GraspRectangles``."""

    @property
    def center_uv(self) -> np.ndarray: ...  # (N, 2) pixels

    @property
    def center_m(self) -> np.ndarray: ...  # (N, 3) camera frame, metres

    @property
    def angle_rad(self) -> np.ndarray: ...  # (N,) radians


# --- the affine maps -----------------------------------------------------------------------------


def image_px_per_crop_px(camera: Camera, center_depth_m: np.ndarray, config: CropConfig) -> np.ndarray:
    """s: (N,) image pixels per crop pixel for grasp centres at ``center_depth_m`` (N,) metres."""
    z = np.asarray(center_depth_m, dtype=np.float64)
    if config.scale == "pixel":
        return np.full(z.shape, config.extent / config.size_px)
    return (config.extent / config.size_px) / camera.pixel_size_at(z)


def crop_affines(
    center_uv: np.ndarray, angle_rad: np.ndarray, scale: np.ndarray, size_px: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-candidate affine maps between image and crop pixels.

    center_uv: (N, 2) image pixels; angle_rad: (N,) ψ; scale: (N,) image pixels per crop pixel.
    Returns (image_to_crop (N, 2, 3), crop_to_image (N, 2, 3)), float64: ``p' = A[:, :2] p + A[:, 2]``.
    """
    c = np.asarray(center_uv, dtype=np.float64).reshape(-1, 2)
    psi = np.asarray(angle_rad, dtype=np.float64).reshape(-1)
    s = np.asarray(scale, dtype=np.float64).reshape(-1)
    if not (len(c) == len(psi) == len(s)):
        raise ValueError(f"crop_affines: lengths differ: center_uv {len(c)}, angle_rad {len(psi)}, scale {len(s)}")
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("crop_affines: scale must be positive and finite")
    cos, sin = np.cos(psi), np.sin(psi)
    c0 = (size_px - 1) / 2.0
    c2i = np.empty((len(c), 2, 3))
    c2i[:, 0, 0], c2i[:, 0, 1] = s * cos, -s * sin
    c2i[:, 1, 0], c2i[:, 1, 1] = s * sin, s * cos
    c2i[:, :, 2] = c - (c2i[:, :, 0] + c2i[:, :, 1]) * c0
    i2c = np.empty_like(c2i)
    i2c[:, 0, 0], i2c[:, 0, 1] = cos / s, sin / s
    i2c[:, 1, 0], i2c[:, 1, 1] = -sin / s, cos / s
    i2c[:, :, 2] = c0 - np.einsum("nij,nj->ni", i2c[:, :, :2], c)
    return i2c, c2i


def apply_affines(affines: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Map points through per-candidate affines.

    affines: (N, 2, 3); uv: (N, 2) or (N, K, 2) pixels  ->  same shape as ``uv``, float64.
    """
    A = np.asarray(affines, dtype=np.float64)
    p = np.asarray(uv, dtype=np.float64)
    if A.ndim != 3 or A.shape[1:] != (2, 3):
        raise ValueError(f"affines: expected (N, 2, 3), got {A.shape}")
    if p.shape[-1:] != (2,) or p.shape[0] != A.shape[0] or p.ndim not in (2, 3):
        raise ValueError(f"uv: expected ({A.shape[0]}, 2) or ({A.shape[0]}, K, 2), got {p.shape}")
    if p.ndim == 2:
        return np.einsum("nij,nj->ni", A[:, :, :2], p) + A[:, :, 2]
    return np.einsum("nij,nkj->nki", A[:, :, :2], p) + A[:, None, :, 2]


def invert_affines(affines: np.ndarray) -> np.ndarray:
    """(N, 2, 3) -> (N, 2, 3) inverse affine maps."""
    A = np.asarray(affines, dtype=np.float64)
    inv = np.linalg.inv(A[:, :, :2])
    return np.concatenate([inv, -np.einsum("nij,nj->ni", inv, A[:, :, 2])[:, :, None]], axis=2)


# --- the crops -----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Crops:
    """A batch of grasp images and the maps between their pixels and the scene's image pixels.

    images: (N, C, S, S) float32: C = ``config.channels``, normalised height (and validity), see
        the module docstring.
    image_to_crop: (N, 2, 3) float64; crop_to_image: (N, 2, 3) float64.
    center_depth_m: (N,) float64 depth of each grasp centre (the normalisation's zero).
    config: the :class:`CropConfig` used.
    """

    images: np.ndarray
    image_to_crop: np.ndarray
    crop_to_image: np.ndarray
    center_depth_m: np.ndarray
    config: CropConfig

    def __len__(self) -> int:
        return len(self.images)

    def to_image(self, uv_crop: np.ndarray) -> np.ndarray:
        """Crop pixels (N, 2) or (N, K, 2) -> image pixels, same shape."""
        return apply_affines(self.crop_to_image, uv_crop)

    def to_crop(self, uv_image: np.ndarray) -> np.ndarray:
        """Image pixels (N, 2) or (N, K, 2) -> crop pixels, same shape."""
        return apply_affines(self.image_to_crop, uv_image)


class CropSources:
    """The images crops of one scene are resampled from, per anti-aliasing box size (cached).

    Cutting the crops of a few candidates (the one the app shows) costs mostly the whole-image box
    filters of :func:`_source_images`; a scene's sources, kept here, make the next cut cheap.
    depth: (H, W) float32 metres; valid: (H, W) bool. Thread-safe.
    """

    def __init__(self, depth: np.ndarray, valid: np.ndarray) -> None:
        self.depth, self.valid = depth, valid
        self._by_box: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()

    def get(self, box: int) -> tuple[np.ndarray, np.ndarray]:
        """(depth with NaN where nothing is valid, valid share), both (H, W) float32, for ``box``."""
        with self._lock:
            if box not in self._by_box:
                self._by_box[box] = _source_images(self.depth, self.valid, box)
            return self._by_box[box]


def extract_crops(
    scene: Scene,
    grasps: GraspLike,
    config: CropConfig,
    method: Method = "warp_affine",
    sources: CropSources | None = None,
) -> Crops:
    """Grasp images of ``grasps`` (``Candidates`` or ``GraspRectangles``) on ``scene``.

    Returns :class:`Crops` with images (N, C, S, S) float32. ``method`` picks the resampler:
    "warp_affine" (one small S x S cv2.warpAffine per candidate; the fastest measured here, see
    ``binpick bench``), "remap" (one cv2.remap on stacked per-candidate maps) or "grid_sample"
    (torch); they agree to float32 rounding of the sampling positions. ``sources``: the scene's
    cached source images (:class:`CropSources` of ``scene.depth`` and ``scene.valid``), or None.
    """
    center_uv = np.asarray(grasps.center_uv, dtype=np.float64).reshape(-1, 2)
    depth_c = np.asarray(grasps.center_m, dtype=np.float64).reshape(-1, 3)[:, 2]
    scale = image_px_per_crop_px(scene.camera, depth_c, config)
    i2c, c2i = crop_affines(center_uv, np.asarray(grasps.angle_rad), scale, config.size_px)
    images = sample_crops(scene.depth, scene.valid, c2i, depth_c, config, method, sources)
    return Crops(images=images, image_to_crop=i2c, crop_to_image=c2i, center_depth_m=depth_c, config=config)


def sample_crops(
    depth: np.ndarray,
    valid: np.ndarray,
    crop_to_image: np.ndarray,
    center_depth_m: np.ndarray,
    config: CropConfig,
    method: Method = "warp_affine",
    sources: CropSources | None = None,
) -> np.ndarray:
    """Resample and normalise crops.

    depth: (H, W) metres; valid: (H, W) bool; crop_to_image: (N, 2, 3); center_depth_m: (N,);
    sources: cached source images of this depth and validity (:class:`CropSources`), or None.
    Returns (N, C, S, S) float32, C = ``config.channels``.
    """
    S = config.size_px
    n = len(crop_to_image)
    if n == 0:
        return np.zeros((0, config.channels, S, S), np.float32)
    if method not in ("remap", "grid_sample", "warp_affine"):
        raise ValueError(f"method: expected 'remap', 'grid_sample' or 'warp_affine', got {method!r}")
    sample = {"remap": _sample_remap, "grid_sample": _sample_grid_sample, "warp_affine": _sample_warp_affine}[method]
    z = np.empty((n, S, S), np.float32)
    share = np.empty((n, S, S), np.float32) if config.channels == 2 else None
    for box, group in _box_groups(crop_to_image, config.antialias):  # a few groups per scene
        depth_nan, valid_share = _source_images(depth, valid, box) if sources is None else sources.get(box)
        # crops in image-row order read the source image with far fewer cache misses
        index = group[np.argsort(crop_to_image[group, 1, 2], kind="stable")]
        z[index] = sample(depth_nan, crop_to_image[index], S)
        if share is not None:
            share[index] = np.nan_to_num(sample(valid_share, crop_to_image[index], S), nan=0.0)
    height = _normalise(z, np.asarray(center_depth_m, dtype=np.float32), config)
    if share is None:
        return height[:, None]
    return np.stack([height, np.clip(share, 0.0, 1.0)], axis=1)


def display_height(images: np.ndarray) -> np.ndarray:
    """(N, C, S, S) crops -> (N, S, S) float32 heights for showing them: channel 0, with pixels the
    validity channel (when there is one) marks as mostly unmeasured at -1, as version-1 crops draw holes."""
    x = np.asarray(images, dtype=np.float32)
    height = x[:, 0].copy()
    if x.shape[1] > 1:
        height[x[:, 1] < 0.5] = -1.0
    return height


def crop_pixel_scale(crop_to_image: np.ndarray) -> np.ndarray:
    """(N, 2, 3) -> (N,) image pixels per crop pixel (the length of a crop pixel's x step)."""
    return np.hypot(crop_to_image[:, 0, 0], crop_to_image[:, 1, 0])


def _box_groups(crop_to_image: np.ndarray, antialias: bool) -> list[tuple[int, np.ndarray]]:
    """[(box size in image pixels, indices of the crops using it)]: 1 (no filter) for all without
    ``antialias``, else ``round(s)`` per crop."""
    if not antialias:
        return [(1, np.arange(len(crop_to_image)))]
    box = np.maximum(1, np.rint(crop_pixel_scale(crop_to_image))).astype(np.int64)
    return [(int(k), np.flatnonzero(box == k)) for k in np.unique(box)]


def _source_images(depth: np.ndarray, valid: np.ndarray, box: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) depth and validity -> (depth float32 with NaN where nothing is valid, valid share
    float32 in [0, 1]), both averaged over a ``box`` x ``box`` window when ``box`` > 1 (depth over
    its valid pixels only)."""
    share = valid.astype(np.float32)
    if box <= 1:
        return np.where(valid, depth, np.float32(np.nan)).astype(np.float32, copy=False), share
    filled = np.where(valid, depth, 0.0).astype(np.float32)
    share = cv2.boxFilter(share, -1, (box, box), normalize=True, borderType=cv2.BORDER_REFLECT)
    total = cv2.boxFilter(filled, -1, (box, box), normalize=True, borderType=cv2.BORDER_REFLECT)
    seen = share > 1e-4
    mean = np.full(depth.shape, np.nan, np.float32)
    np.divide(total, share, out=mean, where=seen)
    return mean, np.where(seen, share, np.float32(0.0))


def _normalise(z: np.ndarray, center_depth_m: np.ndarray, config: CropConfig) -> np.ndarray:
    """Resampled (N, S, S) depth in metres, NaN where invalid -> (N, S, S) normalised height, in place."""
    np.subtract(center_depth_m[:, None, None], z, out=z)
    z *= np.float32(1.0 / config.depth_range_m)
    np.minimum(z, np.float32(1.0), out=z)
    np.maximum(z, np.float32(-1.0), out=z)
    return np.where(np.isnan(z), np.float32(config.invalid_value), z)


def _crop_maps(crop_to_image: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2, 3) -> map_x, map_y: (N, S, S) float32 image coordinates of every crop pixel."""
    A = crop_to_image.astype(np.float32)
    j = np.arange(S, dtype=np.float32)
    # separable: x[n, row, col] = a00 * col + (a01 * row + a02)
    map_x = (A[:, 0, 0, None] * j)[:, None, :] + (A[:, 0, 1, None] * j + A[:, 0, 2, None])[:, :, None]
    map_y = (A[:, 1, 0, None] * j)[:, None, :] + (A[:, 1, 1, None] * j + A[:, 1, 2, None])[:, :, None]
    return map_x, map_y


def _sample_remap(image: np.ndarray, crop_to_image: np.ndarray, S: int) -> np.ndarray:
    """(H, W) float32 -> (N, S, S) float32 through cv2.remap on stacked maps; NaN outside."""
    map_x, map_y = _crop_maps(crop_to_image, S)
    n = len(crop_to_image)
    out = np.empty((n, S, S), np.float32)
    per_call = max(1, (_CV_MAX_ROWS - 1) // S)  # cv2.remap takes maps of under 32767 rows
    for start in range(0, n, per_call):  # a handful of batches, not a loop over candidates
        stop = min(n, start + per_call)
        out[start:stop] = cv2.remap(
            image,
            map_x[start:stop].reshape(-1, S),
            map_y[start:stop].reshape(-1, S),
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float("nan"),
        ).reshape(stop - start, S, S)
    return out


def _sample_grid_sample(image: np.ndarray, crop_to_image: np.ndarray, S: int) -> np.ndarray:
    """(H, W) float32 -> (N, S, S) float32 through one torch grid_sample; NaN outside."""
    import torch

    h, w = image.shape
    map_x, map_y = _crop_maps(crop_to_image, S)
    n = len(crop_to_image)
    outside = (map_x < -0.5) | (map_x > w - 0.5) | (map_y < -0.5) | (map_y > h - 0.5)
    # align_corners=True: -1 and +1 are the centres of the first and last pixels
    grid = np.stack([map_x * (2.0 / (w - 1)) - 1.0, map_y * (2.0 / (h - 1)) - 1.0], axis=-1)
    out = torch.nn.functional.grid_sample(
        torch.from_numpy(image)[None, None],
        torch.from_numpy(grid.reshape(1, n * S, S, 2)),
        mode="bilinear",
        padding_mode="border",
        align_corners=True,
    )[0, 0].numpy()
    out = out.reshape(n, S, S)
    out[outside] = np.nan
    return out


def _sample_warp_affine(image: np.ndarray, crop_to_image: np.ndarray, S: int) -> np.ndarray:
    """(H, W) float32 -> (N, S, S) float32, one small cv2.warpAffine per candidate; NaN outside."""
    out = np.empty((len(crop_to_image), S, S), np.float32)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    for k, A in enumerate(crop_to_image):  # the one accepted per-candidate call: a small S x S warp
        cv2.warpAffine(
            image, A, (S, S), dst=out[k], flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan")
        )
    return out
