"""Antipodal grasp candidates from depth edges (METHOD.md steps 1-4).

1. **Edges.** Depth is filled for edge detection only: dropouts (holes that are small or whose
   rim lies on one surface) from their rim, the other holes (stereo shadows, unlit background)
   with the local background depth (the farthest measured within ``background_px``), so an object standing out
   of its surroundings has an edge where it meets a shadow. The filled depth is smoothed; its
   Sobel gradient (metres of depth per pixel) goes to ``cv2.Canny``'s 16-bit ``dx, dy``
   overload, its hysteresis thresholds given as depth steps between neighbouring pixels. With ``holes="ignore"`` the gradient
   is zeroed wherever its window touches a hole instead: only measured steps are edges.
2. **Normals** at edge pixels: the image-plane depth gradient, normalised. Depth grows away from
   an object standing out of its surroundings, so the gradient is the *outward* normal.
3. **Pairs.** From each (sub-sampled) edge pixel ``c1`` the sampler steps along the inward
   normal ``-n1``, one pixel per step for a fixed number of vectorised steps (enough for the
   gripper's largest opening at that depth), and takes the first edge pixel met as ``c2``.
   Both contacts are moved onto the near side of their depth step and must have usable depth
   (holes are never contacts); their 3D distance must lie in the gripper's opening range
   (metres); with ``u = (c2 - c1) / |c2 - c1|`` (the 3D stroke, as the width; the normals are
   those of the faces seen edge-on, ``(n, 0)``) both contacts must lie in the friction cone: ``angle(u, n2) <= atan(mu)`` and ``angle(-u, n1) <= atan(mu)``. The second
   test is what rejects the empty space between two adjacent objects, whose normals face each
   other. Each contact must stand ``min_height_m`` above the (filled) depth ``step_probe_px``
   outside it, so a finger has room beside it (no grasps on the floor, on depth-quantisation
   terraces or between two shadows). The region of interest, if any, must contain both
   contacts; the grasp centre must have valid depth.
4. **Suppression.** Near-duplicates (centres within ``nms_radius_px`` and angles within
   ``nms_angle_rad``) are suppressed in favour of the higher friction-cone margin, through a
   grid over centre and angle (no all-pairs matrix), then the best ``max_candidates`` are kept.

No Python loop runs over pixels, edges or pairs. The result depends only on the scene, the
gripper, the config (its ``seed`` picks which edge pixels start a march when there are more than
``max_seeds``) and the region of interest.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any, Literal

import cv2
import numpy as np

from model.gripper import Gripper
from store.camera import Camera
from store.candidates import Candidates, candidate_ids
from store.errors import ConfigError, check_fields
from store.scene import Scene

_GRADIENT_QUANTUM_M = 1e-5  # metres per pixel per int16 unit fed to cv2.Canny (range +-0.33 m/px)


@dataclass(frozen=True)
class SamplerConfig:
    """Parameters of the antipodal sampler (the gripper's geometry comes from the gripper file).

    Pixel-valued fields suit 1280x1024 images of a bin about 0.5 m away; scale them with the
    image for other cameras.
    """

    edge_low_m: float = 0.002
    """Canny low threshold: a depth step (m) between neighbouring pixels that continues an edge."""
    edge_high_m: float = 0.004
    """Canny high threshold: a depth step (m) between neighbouring pixels that starts an edge."""
    smooth_px: float = 1.0
    """Gaussian sigma (pixels) on the hole-filled depth before the gradient; 0 = none."""
    holes: Literal["far", "ignore"] = "far"
    """far: holes above small_hole_px are background (objects beside them have edges); ignore: only measured steps are edges."""
    small_hole_px: int = 100
    """Area (pixels) up to which a hole is always a dropout on a surface, filled from its rim (no edges)."""
    dropout_rim_m: float = 0.005
    """A hole whose rim varies less than this in depth is a dropout on one surface, whatever its size."""
    background_px: int = 150
    """Window (pixels) of the local background: the farthest depth measured around a pixel."""
    min_height_m: float = 0.005
    """Each contact must be at least this much nearer the camera than the depth just outside it."""
    step_probe_px: int = 3
    """How far (pixels) outside a contact, along its normal, that depth is read."""
    depth_min_m: float | None = None
    """Depth nearer than this is treated as a hole (stereo outliers); None = no limit."""
    depth_max_m: float | None = None
    """Depth farther than this is treated as a hole (outliers, the floor beyond the bin); None = no limit."""
    max_seeds: int = 10000
    """At most this many edge pixels (a seeded random subset) start a march."""
    march_start_px: int = 3
    """First step of a march (skips the start pixel's own edge)."""
    max_march_px: int = 400
    """Most steps of a march, whatever the gripper's opening at that depth."""
    nms_radius_px: float = 6.0
    """Candidates whose centres are closer than this ..."""
    nms_angle_rad: float = math.radians(15.0)
    """... and whose angles differ by less than this are duplicates: the better one is kept."""
    max_candidates: int = 2000
    """At most this many candidates, best friction-cone margin first."""
    require_valid_center: bool = True
    """Drop candidates whose centre pixel has no valid depth."""
    seed: int = 0
    """Seed of the edge-pixel subset (sampling is deterministic for a seed)."""

    def __post_init__(self) -> None:
        def fail(name: str, what: str) -> None:
            raise ConfigError(f"sampler: {name} must be {what}, got {getattr(self, name)!r}")

        for name in ("edge_low_m", "edge_high_m", "nms_radius_px", "nms_angle_rad", "dropout_rim_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                fail(name, "a positive number")
        if self.edge_low_m > self.edge_high_m:
            fail("edge_low_m", f"at most edge_high_m ({self.edge_high_m})")
        if self.edge_high_m > 0.1:
            fail("edge_high_m", "at most 0.1 m")
        if not isinstance(self.smooth_px, int | float) or not 0 <= self.smooth_px <= 20:
            fail("smooth_px", "a number in [0, 20]")
        if (
            isinstance(self.min_height_m, bool)
            or not isinstance(self.min_height_m, int | float)
            or not self.min_height_m >= 0
        ):
            fail("min_height_m", "a number of metres >= 0")
        for name in ("depth_min_m", "depth_max_m"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int | float) or not value > 0):
                fail(name, "a positive number of metres or None")
        if self.depth_min_m is not None and self.depth_max_m is not None and self.depth_min_m >= self.depth_max_m:
            fail("depth_min_m", f"below depth_max_m ({self.depth_max_m})")
        if self.holes not in ("far", "ignore"):
            fail("holes", "'far' or 'ignore'")
        if self.nms_angle_rad > math.pi / 2:
            fail("nms_angle_rad", "at most pi/2")
        for name, low in (
            ("small_hole_px", 0),
            ("background_px", 3),
            ("step_probe_px", 1),
            ("max_seeds", 1),
            ("march_start_px", 1),
            ("max_march_px", 2),
            ("max_candidates", 1),
            ("seed", 0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                fail(name, f"an integer >= {low}")
        if self.max_march_px <= self.march_start_px:
            fail("max_march_px", f"above march_start_px ({self.march_start_px})")
        if not isinstance(self.require_valid_center, bool):
            fail("require_valid_center", "true or false")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SamplerConfig:
        check_fields(data, cls, "sampler")
        return cls(**data)


@dataclass(frozen=True)
class RegionOfInterest:
    """Where contacts may lie: pixel polygons, a 3D box in the camera frame, or both.

    polygons_uv: one or more polygons (their union), each ((u, v), ...) with at least 3
    vertices, pixels; e.g. the floor of each bin. box_min_m / box_max_m: opposite corners
    (x, y, z) of an axis-aligned box in the camera frame, metres; a pixel is inside when its
    measured 3D point is (pixels without depth are outside). With both, a pixel must be in a
    polygon and in the box.
    """

    polygons_uv: tuple[tuple[tuple[float, float], ...], ...] | None = None
    box_min_m: tuple[float, float, float] | None = None
    box_max_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.polygons_uv is None and self.box_min_m is None and self.box_max_m is None:
            raise ConfigError("roi: give a polygon or a box")
        if self.polygons_uv is not None:
            if len(self.polygons_uv) == 0:
                raise ConfigError("roi: polygons_uv is empty")
            for k, polygon in enumerate(self.polygons_uv):
                try:
                    poly = np.asarray(polygon, dtype=np.float64)
                except (TypeError, ValueError):
                    poly = np.zeros((0, 0))
                if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.isfinite(poly).all():
                    raise ConfigError(f"roi: polygon {k} needs at least 3 finite (u, v) vertices, got {polygon!r}")
        if (self.box_min_m is None) != (self.box_max_m is None):
            raise ConfigError("roi: box_min_m and box_max_m go together")
        if self.box_min_m is not None and self.box_max_m is not None:
            lo, hi = np.asarray(self.box_min_m, np.float64), np.asarray(self.box_max_m, np.float64)
            if lo.shape != (3,) or hi.shape != (3,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
                raise ConfigError(
                    f"roi: box corners must be 3 finite numbers each, got {self.box_min_m!r}, {self.box_max_m!r}"
                )
            if np.any(lo >= hi):
                raise ConfigError(
                    f"roi: box_min_m {self.box_min_m} must be below box_max_m {self.box_max_m} on every axis"
                )

    def mask(self, scene: Scene) -> np.ndarray:
        """(H, W) bool, True inside the region."""
        inside = np.ones((scene.height, scene.width), bool)
        if self.polygons_uv is not None:
            poly = np.zeros((scene.height, scene.width), np.uint8)
            # fillPoly takes integer vertices: 8 fractional bits keep sub-pixel precision
            vertices = [np.round(np.asarray(p) * 256).astype(np.int32) for p in self.polygons_uv]
            for v in vertices:  # a few polygons, filled one by one so overlaps stay inside
                cv2.fillPoly(poly, [v], 1, lineType=cv2.LINE_8, shift=8)
            inside &= poly.astype(bool)
        if self.box_min_m is not None and self.box_max_m is not None:
            points = scene.point_map()
            with np.errstate(invalid="ignore"):
                in_box = np.all((points >= self.box_min_m) & (points <= self.box_max_m), axis=2)
            inside &= in_box & scene.valid
        return inside

    def to_dict(self) -> dict[str, Any]:
        return {k: (None if v is None else np.asarray(v).tolist()) for k, v in asdict(self).items()}


# --- 1 and 2: edges and normals ------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class EdgeMap:
    """Depth edges of a scene.

    edges: (H, W) bool Canny edges (inside the region of interest when one was given).
    grad_u, grad_v: (H, W) float32 depth gradient d/du, d/dv (metres per pixel) of the filled,
        smoothed depth; its direction at an edge is the outward normal.
    filled: (H, W) float32 the hole-filled depth (metres) the edges were found on.
    """

    edges: np.ndarray
    grad_u: np.ndarray
    grad_v: np.ndarray
    filled: np.ndarray

    def gradient_at(self, uv: np.ndarray) -> np.ndarray:
        """(K, 2) float32 gradient at integer pixels ``uv`` (K, 2)."""
        return np.stack([self.grad_u[uv[:, 1], uv[:, 0]], self.grad_v[uv[:, 1], uv[:, 0]]], axis=1)

    def edge_pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """(K, 2) int64 edge pixels (u, v) in row-major order and their (K, 2) float32 unit outward normals."""
        rows, cols = np.nonzero(self.edges)
        uv = np.stack([cols, rows], axis=1)
        return uv, _unit2(self.gradient_at(uv))


def _unit2(g: np.ndarray) -> np.ndarray:
    return (g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-12)).astype(np.float32)


@dataclass(frozen=True, eq=False)
class Background:
    """The farthest usable depth within about ``window_px`` of each pixel, on a coarse grid.

    coarse: (ceil(H / block), ceil(W / block)) float32 metres, 0 where no depth is that near.
    """

    coarse: np.ndarray
    block: int
    shape: tuple[int, int]

    def filled(self) -> Background:
        """The same, with the farthest depth of the scene where no depth was near enough."""
        coarse = np.where(self.coarse > 0, self.coarse, np.float32(self.coarse.max()))
        return Background(coarse, self.block, self.shape)

    def full(self) -> np.ndarray:
        """(H, W) float32 at every pixel."""
        h, w = self.shape
        hb, wb = self.coarse.shape
        up = cv2.resize(self.coarse, (wb * self.block, hb * self.block), interpolation=cv2.INTER_NEAREST)
        return up[:h, :w]


def local_background(depth: np.ndarray, usable: np.ndarray, window_px: int) -> Background:
    """:class:`Background` of the usable depth: 2x2 max-pooling down to blocks of about a tenth
    of the window, then a max filter of the window's size on that grid."""
    h, w = depth.shape
    levels = max(0, int(math.log2(max(1, window_px // 10))))
    block = 2**levels
    hb, wb = -(-h // block), -(-w // block)
    coarse = np.zeros((hb * block, wb * block), np.float32)
    coarse[:h, :w] = np.where(usable, depth, np.float32(0.0))
    for _ in range(levels):  # log2(block) halvings of the image, not a loop over pixels
        coarse = np.maximum(
            np.maximum(coarse[0::2, 0::2], coarse[1::2, 0::2]), np.maximum(coarse[0::2, 1::2], coarse[1::2, 1::2])
        )
    k = 2 * (window_px // (2 * block)) + 1
    return Background(cv2.dilate(coarse, np.ones((k, k), np.uint8)), block, (h, w))


def fill_holes(
    depth: np.ndarray, usable: np.ndarray, small_hole_px: int, dropout_rim_m: float, background: Background
) -> np.ndarray:
    """(H, W) float32 depth with its holes filled, for edge detection only.

    A hole (connected region without usable depth) is a *dropout* on a surface when its rim
    (the usable pixels around it) varies by at most ``dropout_rim_m`` in depth, or when it has
    at most ``small_hole_px`` pixels: it takes the nearest depth of its rim and makes no edge
    (a textureless patch on a part or on the calibration plate). Any other hole is a stereo
    shadow or unlit background: it gets the local ``background`` depth (the farthest measured
    nearby; the farthest in the scene where nothing is near), so an object standing out of its
    surroundings next to one has an edge there.
    """
    if not usable.any() or usable.all():
        return np.where(usable, depth, np.float32(0.0)).astype(np.float32)
    holes = (~usable).view(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=8)
    # the rim of each hole: usable pixels next to it, with the hole's label (the larger of two)
    neighbour = cv2.dilate(labels.astype(np.float32), np.ones((3, 3), np.uint8))
    rim = usable & (neighbour > 0)
    rim_label = neighbour[rim].astype(np.int64)
    rim_depth = depth[rim]
    rim_min = np.full(n, np.inf, np.float32)
    rim_max = np.full(n, -np.inf, np.float32)
    np.minimum.at(rim_min, rim_label, rim_depth)
    np.maximum.at(rim_max, rim_label, rim_depth)
    dropout = (stats[:, cv2.CC_STAT_AREA] <= small_hole_px) | (rim_max - rim_min <= dropout_rim_m)
    dropout &= np.isfinite(rim_min)
    dropout[0] = False  # label 0: the usable pixels
    far = background.filled().full()
    per_label = np.where(dropout, rim_min, np.float32(0.0)).astype(np.float32)
    fill = per_label[labels]
    return np.where(usable, depth, np.where(fill > 0, fill, far)).astype(np.float32, copy=False)


def usable_depth(scene: Scene, config: SamplerConfig) -> np.ndarray:
    """(H, W) bool: valid depth inside ``[depth_min_m, depth_max_m]`` (when those are set)."""
    usable = scene.valid.copy()
    if config.depth_min_m is not None:
        usable &= scene.depth >= config.depth_min_m
    if config.depth_max_m is not None:
        usable &= scene.depth <= config.depth_max_m
    return usable


def detect_edges(
    scene: Scene,
    config: SamplerConfig,
    roi_mask: np.ndarray | None = None,
    usable: np.ndarray | None = None,
    background: Background | None = None,
) -> EdgeMap:
    """Canny edges and depth gradient of ``scene`` (step 1 of the module docstring).

    usable: (H, W) bool pixels whose depth counts (default :func:`usable_depth`); background:
    the scene's :func:`local_background` (computed when not given).
    """
    usable = usable_depth(scene, config) if usable is None else usable
    if config.holes == "far":
        if background is None:
            background = local_background(scene.depth, usable, config.background_px)
        filled = fill_holes(scene.depth, usable, config.small_hole_px, config.dropout_rim_m, background)
    else:
        fill_value = np.float32(scene.depth[usable].max() if usable.any() else 1.0)
        filled = np.where(usable, scene.depth, fill_value).astype(np.float32)
    unsmoothed = filled
    if config.smooth_px > 0:
        filled = cv2.GaussianBlur(filled, (0, 0), config.smooth_px)
    gu = cv2.Sobel(filled, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
    gv = cv2.Sobel(filled, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
    if config.holes == "ignore":  # no gradient where the smoothing and Sobel windows reach a hole
        reach = 3 + 2 * math.ceil(3 * config.smooth_px)
        measured = cv2.erode(usable.view(np.uint8), np.ones((reach, reach), np.uint8))
        gu *= measured
        gv *= measured
    du, dv = (_to_int16(g * np.float32(1 / _GRADIENT_QUANTUM_M)) for g in (gu, gv))
    per_step = step_response(config.smooth_px) / _GRADIENT_QUANTUM_M  # Canny units per metre of step
    edges = cv2.Canny(du, dv, config.edge_low_m * per_step, config.edge_high_m * per_step, L2gradient=True).astype(bool)
    edges[[0, -1], :] = False
    edges[:, [0, -1]] = False
    edges &= cv2.dilate(usable.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)  # none deep inside holes
    if roi_mask is not None:
        edges &= roi_mask
    return EdgeMap(edges=edges, grad_u=gu, grad_v=gv, filled=unsmoothed)


def step_response(smooth_px: float) -> float:
    """Peak gradient (per pixel) that a unit depth step between two pixels makes after the
    smoothing and the Sobel filter of :func:`detect_edges`: thresholds are given as steps."""
    step = np.zeros((9, 64), np.float32)
    step[:, 32:] = 1.0
    if smooth_px > 0:
        step = cv2.GaussianBlur(step, (0, 0), smooth_px, borderType=cv2.BORDER_REPLICATE)
    return float(cv2.Sobel(step, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8, borderType=cv2.BORDER_REPLICATE)[4].max())


def _to_int16(a: np.ndarray) -> np.ndarray:
    np.clip(a, -32000, 32000, out=a)
    return a.astype(np.int16)


# --- 3: pairs ------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Pairs:
    """Contact pairs before suppression: (M, 2, 2) int pixels, (M, 2, 2) outward normals."""

    contacts_uv: np.ndarray
    normals: np.ndarray


def _select_seeds(edge_uv: np.ndarray, normals: np.ndarray, config: SamplerConfig) -> tuple[np.ndarray, np.ndarray]:
    k = len(edge_uv)
    if k <= config.max_seeds:
        return edge_uv, normals
    pick = np.sort(np.random.default_rng(config.seed).choice(k, config.max_seeds, replace=False))
    return edge_uv[pick], normals[pick]


def march_to_first_edge(
    edges: np.ndarray,
    start_uv: np.ndarray,
    direction: np.ndarray,
    max_steps: np.ndarray,
    first_step: int,
    block: int = 24,
) -> np.ndarray:
    """From each start pixel, step along ``direction`` to the first edge pixel met.

    edges: (H, W) bool; start_uv: (K, 2) int pixels; direction: (K, 2) unit; max_steps: (K,)
    the longest march of each (pixels). Returns (K, 2) int64 edge pixels, -1 where none was met
    within ``max_steps``. The march advances all rays together, ``block`` one-pixel steps at a
    time (a few blocks, not a loop over rays), retiring rays as they hit. A ray crossing an
    8-connected edge between its pixels is caught by testing a 3x3-thickened edge map and
    snapping the hit to the nearest true edge pixel around it.
    """
    w = edges.shape[1]
    k = len(start_uv)
    out = np.full((k, 2), -1, np.int64)
    if k == 0:
        return out
    limit = np.asarray(max_steps, np.float32)
    last = int(np.max(limit, initial=0))
    pad = last + 2  # a border wide enough that no ray leaves the padded map: no bounds checks
    thick = cv2.dilate(edges.astype(np.uint8), np.ones((3, 3), np.uint8))
    flat = cv2.copyMakeBorder(thick, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0).ravel().astype(bool)
    row = w + 2 * pad
    origin = start_uv.astype(np.float32) + np.float32(pad + 0.5)  # +0.5: truncation rounds
    direction = direction.astype(np.float32)
    active = np.nonzero(limit >= first_step)[0]
    for start in range(first_step, last + 1, block):  # ceil(max_steps / block) blocks
        if active.size == 0:
            break
        steps = np.arange(start, min(start + block, last + 1), dtype=np.float32)
        u = (origin[active, 0, None] + steps * direction[active, 0, None]).astype(np.int32)
        v = (origin[active, 1, None] + steps * direction[active, 1, None]).astype(np.int32)
        hit = flat[v * row + u]
        any_hit = hit.any(axis=1)
        first = hit.argmax(axis=1)
        rows = np.nonzero(any_hit)[0]
        within = steps[first[rows]] <= limit[active[rows]]
        rows = rows[within]
        out[active[rows]] = _snap_to_edge(edges, u[rows, first[rows]] - pad, v[rows, first[rows]] - pad)
        active = active[~any_hit & (limit[active] > steps[-1])]
    return out


_NEIGHBOURS = np.array([(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)])


def _snap_to_edge(edges: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(K,) hits on the thickened map -> (K, 2) the nearest true edge pixel in their 3x3 (centre first)."""
    h, w = edges.shape
    uu = np.clip(u[:, None] + _NEIGHBOURS[:, 0], 0, w - 1)
    vv = np.clip(v[:, None] + _NEIGHBOURS[:, 1], 0, h - 1)
    is_edge = edges[vv, uu]
    pick = is_edge.argmax(axis=1)
    r = np.arange(len(u))
    snapped = np.stack([uu[r, pick], vv[r, pick]], axis=1).astype(np.int64)
    snapped[~is_edge.any(axis=1)] = -1
    return snapped


def _near_side(
    depth: np.ndarray, usable: np.ndarray, uv: np.ndarray, outward: np.ndarray, step_m: float, reach_px: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Move contacts onto the near side of their depth step.

    uv: (K, 2) int edge pixels; outward: (K, 2) unit normals. Canny may mark the pixel on the far
    side of a step, or a hole pixel beside the object (hole filling moves edges into holes); the
    contact is then the first usable pixel up to ``reach_px`` steps inward. Returns ((K, 2) int
    pixels, (K,) bool): a contact is valid only on usable depth.
    """
    h, w = depth.shape
    k = np.arange(reach_px + 1, dtype=np.float64)
    probe = np.rint(uv[:, None, :] - k[None, :, None] * outward[:, None, :]).astype(np.int64)  # (K, R, 2)
    probe[..., 0] = np.clip(probe[..., 0], 0, w - 1)
    probe[..., 1] = np.clip(probe[..., 1], 0, h - 1)
    z = depth[probe[..., 1], probe[..., 0]]
    ok = usable[probe[..., 1], probe[..., 0]].copy()
    ok[:, 0] &= ~(ok[:, 1] & (z[:, 0] - z[:, 1] > step_m))  # the far side of a measured step
    first = ok.argmax(axis=1)
    rows = np.arange(len(uv))
    return probe[rows, first], np.asarray(ok.any(axis=1))


def nearest_pixel(uv: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(v, u) int64 row and column indices of the pixels nearest ``uv`` (..., 2), clipped to an
    image of ``shape`` (H, W, ...): ``image[nearest_pixel(uv, image.shape)]`` reads them."""
    u = np.clip(np.rint(uv[..., 0]).astype(np.int64), 0, shape[1] - 1)
    v = np.clip(np.rint(uv[..., 1]).astype(np.int64), 0, shape[0] - 1)
    return v, u


def _depth_at(depth: np.ndarray, usable: np.ndarray | None, uv: np.ndarray) -> np.ndarray:
    """(K,) depth at rounded pixels ``uv`` (K, 2), clipped to the image; +inf where not usable."""
    v, u = nearest_pixel(uv, depth.shape)
    if usable is None:
        return depth[v, u]
    return np.where(usable[v, u], depth[v, u], np.inf)


def find_pairs(
    scene: Scene,
    edge_map: EdgeMap,
    gripper: Gripper,
    config: SamplerConfig,
    usable: np.ndarray,
    roi_mask: np.ndarray | None = None,
) -> Pairs:
    """Antipodal contact pairs (step 3 of the module docstring), before width and friction tests.

    usable: (H, W) bool, pixels whose depth may carry a contact (:func:`usable_depth`).
    """
    edge_uv, normals = _select_seeds(*edge_map.edge_pixels(), config)
    strong = np.any(normals != 0, axis=1)
    edge_uv, normals = edge_uv[strong], normals[strong]
    # enough steps for the largest opening at the seed's depth (the near side of its step)
    z = np.minimum(_depth_at(scene.depth, usable, edge_uv), _depth_at(scene.depth, usable, edge_uv - normals))
    known = np.isfinite(z)
    px_per_m = 1.0 / scene.camera.pixel_size_at(np.where(known, z, 1.0))
    max_steps = np.minimum(np.ceil(gripper.opening_max_m * px_per_m * 1.1) + 2, config.max_march_px)
    max_steps = np.where(known, max_steps, 0)
    other = march_to_first_edge(edge_map.edges, edge_uv, -normals, max_steps, config.march_start_px)
    found = other[:, 0] >= 0
    c1, n1, c2 = edge_uv[found], normals[found], other[found]
    n2 = _unit2(edge_map.gradient_at(c2))
    c1, ok1 = _near_side(scene.depth, usable, c1, n1, config.edge_low_m)
    c2, ok2 = _near_side(scene.depth, usable, c2, n2, config.edge_low_m)
    keep = ok1 & ok2
    # each contact stands min_height_m above the (filled) depth just outside it: room for a finger
    for c, n in ((c1, n1), (c2, n2)):  # the two contacts
        z_out = _depth_at(edge_map.filled, None, c + config.step_probe_px * n)
        keep &= z_out - scene.depth[c[:, 1], c[:, 0]] >= config.min_height_m
    if roi_mask is not None:
        keep &= roi_mask[c1[:, 1], c1[:, 0]] & roi_mask[c2[:, 1], c2[:, 0]]
    return Pairs(
        contacts_uv=np.stack([c1[keep], c2[keep]], axis=1),
        normals=np.stack([n1[keep], n2[keep]], axis=1),
    )


def friction_cone_angles(
    contacts_uv: np.ndarray, normals: np.ndarray, contacts_m: np.ndarray | None = None
) -> np.ndarray:
    """(M, 2) angles (radians) between each contact's outward normal and the line to the other.

    contacts_uv: (M, 2, 2); normals: (M, 2, 2) unit outward, in the image plane. Column 0:
    angle(-u, n1); column 1: angle(u, n2), with u = (c2 - c1) / |c2 - c1|. Both at most
    atan(mu) = inside the cones. With ``contacts_m`` (M, 2, 3) (camera frame, metres) the line is
    the 3D stroke and the normals are those of the faces seen edge-on at the depth edges, ``(n, 0)``:
    the same space as the width test, so a pair a pixel apart whose contacts lie 40 mm apart in
    depth (a stroke along the view) is outside the cones, as it is wide enough in 3D. Without it,
    the image-plane line (pairs at one depth give the same angles either way).
    """
    if contacts_m is None:
        d = contacts_uv[:, 1].astype(np.float64) - contacts_uv[:, 0]
    else:
        d = contacts_m[:, 1].astype(np.float64) - contacts_m[:, 0]
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    u = u[:, :2]  # (n, 0) . u: the stroke's out-of-plane part only shortens its projection
    cos1 = np.sum(-u * normals[:, 0], axis=1)
    cos2 = np.sum(u * normals[:, 1], axis=1)
    return np.arccos(np.clip(np.stack([cos1, cos2], axis=1), -1.0, 1.0))


def contact_friction_angles(scene: Scene, candidates: Candidates) -> np.ndarray:
    """(N, 2) radians: the sampler's friction-cone test (:func:`friction_cone_angles`) on the
    sampler's own normals, for candidates from anywhere (the app's physics hints).

    The normals are the unit depth gradient of :func:`detect_edges` (hole filling, smoothing and
    Sobel of the configuration the candidates were sampled with, recorded in their ``sampler``;
    the default configuration otherwise) at each contact's nearest pixel.
    """
    if not len(candidates):
        return np.zeros((0, 2))
    recorded = candidates.sampler.get("config") if isinstance(candidates.sampler, dict) else None
    try:
        config = SamplerConfig.from_dict(recorded) if isinstance(recorded, dict) else SamplerConfig()
    except (ConfigError, TypeError):  # a configuration of another binpick version
        config = SamplerConfig()
    edge_map = detect_edges(scene, config)
    rows, cols = nearest_pixel(candidates.contacts_uv.reshape(-1, 2), scene.depth.shape)
    normals = _unit2(edge_map.gradient_at(np.stack([cols, rows], axis=1))).reshape(-1, 2, 2)
    # the 3D stroke as the sampler has it: the contact pixels lifted with their depth (the stored
    # contacts where a contact pixel has no depth)
    uv = candidates.contacts_uv.astype(np.float64)
    z = scene.depth[rows, cols].astype(np.float64).reshape(-1, 2)
    lifted = scene.camera.lift(uv, np.where(z > 0, z, 1.0))
    ok = scene.valid[rows, cols].reshape(-1, 2)[..., None]
    contacts_m = np.where(ok, lifted, candidates.contacts_m.astype(np.float64))
    return friction_cone_angles(candidates.contacts_uv, normals, contacts_m)


# --- 4: suppression ------------------------------------------------------------------------------


def suppress_duplicates(
    center_uv: np.ndarray, angle_rad: np.ndarray, score: np.ndarray, radius_px: float, angle_tol_rad: float
) -> np.ndarray:
    """Indices of the candidates that survive non-maximum suppression in centre and angle.

    A candidate is dropped when a better one (higher ``score``; ties: lower index) lies within
    ``radius_px`` and ``angle_tol_rad`` (angles of undirected lines, period π). First the best per
    grid cell of (radius x radius x angle) is kept, then each of those is compared with the
    best of the 27 neighbouring cells. Returns sorted int64 indices.
    """
    n = len(center_uv)
    if n == 0:
        return np.zeros(0, np.int64)
    n_bins = max(1, int(np.pi // angle_tol_rad))
    bin_width = np.pi / n_bins
    cu = np.floor(center_uv[:, 0] / radius_px).astype(np.int64)
    cv = np.floor(center_uv[:, 1] / radius_px).astype(np.int64)
    ca = np.floor((angle_rad + np.pi / 2) / bin_width).astype(np.int64) % n_bins
    cu -= cu.min() - 1
    cv -= cv.min() - 1
    span_u = int(cu.max()) + 2
    key = (cv * span_u + cu) * n_bins + ca
    # best per cell: order by key, then score descending, then index
    order = np.lexsort((np.arange(n), -score, key))
    first = np.ones(n, bool)
    first[1:] = key[order][1:] != key[order][:-1]
    best = order[first]  # one per occupied cell, sorted by key
    best_key = key[best]
    keep = np.ones(len(best), bool)
    for du in (-1, 0, 1):  # 27 neighbour cells: constant work per candidate, vectorised
        for dv in (-1, 0, 1):
            for da in (-1, 0, 1):
                if du == dv == da == 0:
                    continue
                nb_key = ((cv[best] + dv) * span_u + cu[best] + du) * n_bins + (ca[best] + da) % n_bins
                pos = np.searchsorted(best_key, nb_key)
                pos_ok = pos < len(best_key)
                pos = np.where(pos_ok, pos, 0)
                present = pos_ok & (best_key[pos] == nb_key)
                other = best[pos]
                near = np.linalg.norm(center_uv[other] - center_uv[best], axis=1) < radius_px
                dang = np.abs((angle_rad[other] - angle_rad[best] + np.pi / 2) % np.pi - np.pi / 2)
                better = (score[other] > score[best]) | ((score[other] == score[best]) & (other < best))
                keep &= ~(present & near & (dang < angle_tol_rad) & better)
    return np.sort(best[keep])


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


# --- all together --------------------------------------------------------------------------------


def sample_candidates(
    scene: Scene,
    gripper: Gripper,
    config: SamplerConfig,
    roi: RegionOfInterest | None = None,
    timings: dict[str, float] | None = None,
    working: np.ndarray | None = None,
) -> Candidates:
    """Antipodal grasp candidates of ``scene`` for ``gripper``, best friction margin first.

    ``timings``, when given, receives the milliseconds of each stage: ``edges_normals_ms``,
    ``pairing_ms`` (marching, width and friction tests) and ``suppression_ms``. ``working``:
    (H, W) bool, the only pixels whose depth counts (e.g. :func:`model.guards.working_volume`'s);
    the others are holes, like depth outside ``[depth_min_m, depth_max_m]``.
    """
    return sample_with_edges(scene, gripper, config, roi, timings, working)[0]


def sample_with_edges(
    scene: Scene,
    gripper: Gripper,
    config: SamplerConfig,
    roi: RegionOfInterest | None = None,
    timings: dict[str, float] | None = None,
    working: np.ndarray | None = None,
) -> tuple[Candidates, EdgeMap]:
    """:func:`sample_candidates` and the :class:`EdgeMap` the candidates were found on."""
    t0 = time.perf_counter()
    roi_mask = roi.mask(scene) if roi is not None else None
    usable = usable_depth(scene, config)
    if working is not None:
        if working.shape != usable.shape:
            raise ValueError(f"working: expected {usable.shape}, got {working.shape}")
        usable &= working
    background = local_background(scene.depth, usable, config.background_px)
    edge_map = detect_edges(scene, config, roi_mask, usable, background)
    t1 = time.perf_counter()
    pairs = find_pairs(scene, edge_map, gripper, config, usable, roi_mask)
    uv = pairs.contacts_uv.astype(np.float64)
    z = scene.depth[pairs.contacts_uv[..., 1], pairs.contacts_uv[..., 0]].astype(np.float64)
    contacts_m = scene.camera.lift(uv, z)  # (M, 2, 3)
    width_m = np.linalg.norm(contacts_m[:, 1] - contacts_m[:, 0], axis=1)
    cone = friction_cone_angles(uv, pairs.normals, contacts_m)
    half_angle = gripper.friction_half_angle_rad
    ok = (width_m >= gripper.opening_min_m) & (width_m <= gripper.opening_max_m) & np.all(cone <= half_angle, axis=1)
    uv, contacts_m, width_m, cone = uv[ok], contacts_m[ok], width_m[ok], cone[ok]
    swap, angle = canonical_closing(uv)
    uv[swap] = uv[swap][:, ::-1]
    contacts_m[swap] = contacts_m[swap][:, ::-1]
    cone[swap] = cone[swap][:, ::-1]
    center_m = contacts_m.mean(axis=1)
    center_uv = scene.camera.project(center_m)
    good = np.ones(len(uv), bool)
    if config.require_valid_center:
        good &= usable[nearest_pixel(center_uv, usable.shape)]
    uv, contacts_m, width_m, cone = uv[good], contacts_m[good], width_m[good], cone[good]
    angle, center_m, center_uv = angle[good], center_m[good], center_uv[good]
    quality = 1.0 - cone.max(axis=1) / half_angle
    t2 = time.perf_counter()
    # ties in quality are broken by a geometric key, so the input order of pairs does not matter
    order = np.lexsort((uv[:, 1, 1], uv[:, 1, 0], uv[:, 0, 1], uv[:, 0, 0], -quality))
    uv, contacts_m, width_m, angle = uv[order], contacts_m[order], width_m[order], angle[order]
    center_m, center_uv, quality = center_m[order], center_uv[order], quality[order]
    kept = suppress_duplicates(center_uv, angle, quality, config.nms_radius_px, config.nms_angle_rad)
    kept = kept[: config.max_candidates]  # indices are in quality order already
    t3 = time.perf_counter()
    if timings is not None:
        timings.update(edges_normals_ms=(t1 - t0) * 1e3, pairing_ms=(t2 - t1) * 1e3, suppression_ms=(t3 - t2) * 1e3)
    uv, contacts_m, width_m, angle = uv[kept], contacts_m[kept], width_m[kept], angle[kept]
    center_m, center_uv, quality = center_m[kept], center_uv[kept], quality[kept]
    sampler = {
        "method": "antipodal-edge-march",
        "gripper": gripper.to_dict(),
        "config": config.to_dict(),
        "roi": roi.to_dict() if roi is not None else None,
    }
    candidates = Candidates(
        ids=candidate_ids(scene.scene_id, uv),
        contacts_uv=uv.astype(np.float32),
        contacts_m=contacts_m.astype(np.float32),
        center_uv=center_uv.astype(np.float32),
        center_m=center_m.astype(np.float32),
        angle_rad=angle.astype(np.float32),
        width_m=width_m.astype(np.float32),
        width_px=np.linalg.norm(uv[:, 1] - uv[:, 0], axis=1).astype(np.float32),
        finger_px=(gripper.finger_width_m / scene.camera.pixel_size_at(center_m[:, 2])).astype(np.float32),
        quality=quality.astype(np.float32),
        scene_id=scene.scene_id,
        sampler=sampler,
    )
    return candidates, edge_map
