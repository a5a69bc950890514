"""Steps 1 and 2 of :mod:`model.sampling`: depth edges (hole filling, smoothing, Canny on the
depth gradient) and the outward normals at edge pixels."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from model.sampling.config import SamplerConfig
from store.scene import Scene

_GRADIENT_QUANTUM_M = 1e-5  # metres per pixel per int16 unit fed to cv2.Canny (range +-0.33 m/px)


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
        return uv, unit_vectors(self.gradient_at(uv))


def unit_vectors(g: np.ndarray) -> np.ndarray:
    """(..., 2) float32 unit vectors along ``g`` (..., 2); zero where ``g`` is zero."""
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
