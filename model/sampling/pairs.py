"""Step 3 of :mod:`model.sampling`: antipodal contact pairs, marched from edge pixels along
their inward normals to the first edge met, moved onto the near side of their depth steps."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from model.gripper import Gripper
from model.sampling.config import SamplerConfig
from model.sampling.edges import EdgeMap, unit_vectors
from store.scene import Scene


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
    n2 = unit_vectors(edge_map.gradient_at(c2))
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
