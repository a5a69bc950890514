"""Re-rendering a heap without re-casting what cannot have changed: the bin alone, cast once.

A heap is captured again after every pick with the same camera and bin. A pixel whose ray cannot
meet a part (outside the rectangle its box projects to, :func:`instance_footprint`) meets the bin
alone, so its ground truth is the bin's own render's (:func:`background`, cast once per camera and
bin pose in a process); so are its right-camera ray (the stereo shadow test) unless that ray
passes where a part may be in the right image, and every per-pixel term of the stereo capture
(in the right image, not grazing, the grey level). Only the other pixels are cast and computed,
from the second render of a view on (:func:`_reuse`; a view seen once is cast in full).

Where a ray may meet two of the bin's triangles at once (next to a pixel that meets another
triangle or nothing: a *seam*), which triangle it reports depends on the whole scene, so seams are
cast too. The results are the full casts', bit for bit (tests/sim/test_fast_paths.py).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from sim.camera import StereoCameraConfig
from sim.render import (
    NO_HIT,
    GroundTruthImage,
    SceneGeometry,
    pixel_rays,
    right_rays,
    surface_terms,
)
from store.camera import PinholeCamera

#: at most this many views (camera and bin pose) are kept per process (a heap run uses one; about 60 MB each)
KEPT = 2
#: pixels the filled hull of a part's projected box is grown by (its rasterisation and the
#: rounding of where a right-camera ray passes, well under a pixel each, stay inside it)
FOOTPRINT_GROW_PX = 2


@dataclass(frozen=True, eq=False)
class Background:
    """The bin alone seen by one camera (read-only arrays, (H, W) each unless said).

    image: its ground-truth render (normals zeroed where nothing is hit, as
    :func:`sim.render.render_ground_truth` does); seams: bool, pixels whose ray may meet two
    triangles; normal_cast: (H, W, 3) the normals as cast."""

    image: GroundTruthImage
    seams: np.ndarray
    normal_cast: np.ndarray


@dataclass(frozen=True, eq=False)
class StereoBackground:
    """The stereo terms of the bin alone (read-only, (H, W) each): ``in_right``, ``unshadowed``,
    ``not_grazing`` bool, ``grey`` uint8; ``seams`` bool: where the right-camera ray may meet two
    triangles, or the left one does; ``right_pixel`` int64: the right image's flat pixel index
    each right-camera ray passes through (-1 outside the image)."""

    in_right: np.ndarray
    unshadowed: np.ndarray
    not_grazing: np.ndarray
    grey: np.ndarray
    seams: np.ndarray
    right_pixel: np.ndarray


_BACKGROUNDS: dict[tuple[Any, ...], Background] = {}
_STEREO: dict[tuple[Any, ...], StereoBackground] = {}


def _bin_digest(bin_part: tuple[np.ndarray, np.ndarray] | None) -> str:
    """A key for the bin's mesh as cast (float32 vertices, uint32 faces); "" for no bin."""
    if bin_part is None:
        return ""
    vertices, faces = np.asarray(bin_part[0], np.float32), np.asarray(bin_part[1], np.uint32)
    return hashlib.sha256(vertices.tobytes() + faces.tobytes()).hexdigest()


def _seams(triangle: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels with another value of ``triangle`` (H, W) in their 3x3 neighbourhood."""
    h, w = triangle.shape
    padded = np.pad(triangle, 1, mode="edge")
    seams = np.zeros((h, w), bool)
    for dv in (0, 1, 2):
        for du in (0, 1, 2):
            seams |= padded[dv : dv + h, du : du + w] != triangle
    return seams


def _read_only(*arrays: np.ndarray) -> None:
    for array in arrays:
        array.flags.writeable = False


def background(camera: PinholeCamera, bin_part: tuple[np.ndarray, np.ndarray] | None) -> Background:
    """Every pixel ray of ``camera`` cast at the bin alone (or at nothing), kept per camera and bin pose."""
    key = (camera, _bin_digest(bin_part))
    if key not in _BACKGROUNDS:
        if len(_BACKGROUNDS) >= KEPT:
            _BACKGROUNDS.clear()
        shape = (camera.height, camera.width)
        if bin_part is None:
            t, ids = np.full(shape, np.inf, np.float32), np.full(shape, NO_HIT, np.int16)
            normal, seams = np.zeros((*shape, 3), np.float32), np.zeros(shape, bool)
        else:
            t, ids, normal, triangle = SceneGeometry.from_arrays([], bin_part)._cast_rays(pixel_rays(camera)["cast"])
            seams = _seams(np.where(np.isfinite(t), triangle.astype(np.int64), -1))
        hit = np.isfinite(t)
        image = GroundTruthImage(t.astype(np.float32), ids.astype(np.int16),
                                 np.where(hit[..., None], normal, 0.0).astype(np.float32))  # fmt: skip
        _read_only(image.depth, image.instance, image.normal, seams, normal)
        _BACKGROUNDS[key] = Background(image, seams, normal)
    return _BACKGROUNDS[key]


def instance_footprint(camera: PinholeCamera, boxes: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels whose rays may meet one of the boxes, (N, 8, 3) corners in the
    camera's frame: each box projects onto the convex hull of its projected corners, filled here
    (in 1/16 px) and grown by :data:`FOOTPRINT_GROW_PX`; every pixel where a box reaches behind
    the camera or projects far outside the image."""
    h, w = camera.height, camera.width
    if not len(boxes):
        return np.zeros((h, w), bool)
    uv = camera.project(boxes) if (boxes[..., 2] > 1e-3).all() else None  # (N, 8, 2)
    if uv is None or not (np.abs(uv) < 1e5).all():
        return np.ones((h, w), bool)
    mask = np.zeros((h, w), np.uint8)
    for corners in np.rint(uv * 16).astype(np.int32):  # one convex polygon per part
        cv2.fillConvexPoly(mask, cv2.convexHull(corners), 1, lineType=cv2.LINE_8, shift=4)
    size = 2 * FOOTPRINT_GROW_PX + 1
    return cv2.dilate(mask, np.ones((size, size), np.uint8)).astype(bool)


def _changed(geometry: SceneGeometry, camera: PinholeCamera) -> tuple[Background, np.ndarray] | None:
    """The bin's background and the pixels (H, W) bool that may see more than it; None where the
    geometry does not say where its parts are (not from :meth:`SceneGeometry.from_poses`) or
    where the view is not worth a background (:func:`_reuse`)."""
    if geometry.instance_boxes is None or not geometry.reuse_background:
        return None
    bg = background(camera, geometry.bin_part)
    return bg, instance_footprint(camera, geometry.instance_boxes) | bg.seams


_SEEN: set[tuple[Any, ...]] = set()


def _reuse(geometry: SceneGeometry, camera: PinholeCamera) -> bool:
    """Whether the renders of ``geometry`` (from ``camera``) go through the bin's background: from
    the second render of the same view (camera and bin pose) in this process on. A view rendered
    once (a synthetic scene of its own) is cast in full, with no background made for it; a heap
    captured again and again (``evaluate-sim``) pays for its background once. The decision is kept
    on the geometry (:attr:`SceneGeometry.reuse_background`), for its stereo terms too."""
    if geometry.instance_boxes is None:
        return False
    key = (camera, _bin_digest(geometry.bin_part))
    if key not in _BACKGROUNDS and key not in _SEEN:
        if len(_SEEN) >= 64:
            _SEEN.clear()
        _SEEN.add(key)
        return False
    geometry.reuse_background = True
    return True


def cast_pixels(geometry: SceneGeometry, camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`SceneGeometry.cast_rays` of every pixel ray of ``camera`` (:func:`sim.render.pixel_rays`):
    (t (H, W) float32, id (H, W) int16, normal (H, W, 3) float32), only the rays that may see
    more than the bin cast (module docstring)."""
    rays = pixel_rays(camera)["cast"]
    changed = _changed(geometry, camera) if _reuse(geometry, camera) else None
    if changed is None:
        return geometry.cast_rays(rays)
    bg, mask = changed
    t, ids, normal = np.array(bg.image.depth), np.array(bg.image.instance), np.array(bg.normal_cast)
    if mask.any():
        t[mask], ids[mask], normal[mask] = geometry.cast_rays(rays[mask])
    return t, ids, normal


def stereo_background(config: StereoCameraConfig, bin_part: tuple[np.ndarray, np.ndarray] | None) -> StereoBackground:
    """The stereo terms of the bin alone (:class:`StereoBackground`), kept per camera and bin pose."""
    left = config.left
    bg = background(left, bin_part)
    key = (left, config.right_cx, config.baseline_m, config.shadow_tolerance_m, config.grazing_limit_deg,
           _bin_digest(bin_part))  # fmt: skip
    if key not in _STEREO:
        if len(_STEREO) >= KEPT:
            _STEREO.clear()
        rays = pixel_rays(left)
        depth = bg.image.depth
        hit = np.isfinite(depth)
        right = right_rays(config, depth, rays["x"], rays["y"])
        in_right = hit & (right["u"] >= -0.5) & (right["u"] < left.width - 0.5)
        seams = bg.seams.copy()
        if bin_part is None:
            t = np.full(depth.shape, np.inf, np.float32)
        else:
            buffer = np.empty((*depth.shape, 6), np.float32)
            buffer[..., :3], buffer[..., 3:] = config.right_origin, right["unit"]
            t, _, _, triangle = SceneGeometry.from_arrays([], bin_part)._cast_rays(buffer)
            seams |= _seams(np.where(np.isfinite(t), triangle.astype(np.int64), -1))
        unshadowed = hit & (np.abs(t - right["dist"]) < config.shadow_tolerance_m)
        not_grazing, grey = surface_terms(config, depth, bg.image.instance, bg.image.normal, rays["unit"])
        col, row = np.rint(right["u"]), np.rint(right["v"])
        inside = (col >= 0) & (col < config.right.width) & (row >= 0) & (row < config.right.height)
        right_pixel = np.where(inside, np.where(inside, row, 0) * config.right.width + np.where(inside, col, 0), -1)
        terms = StereoBackground(in_right, unshadowed, not_grazing, grey, seams, right_pixel.astype(np.int64))
        _read_only(terms.in_right, terms.unshadowed, terms.not_grazing, terms.grey, terms.seams, terms.right_pixel)
        _STEREO[key] = terms
    return _STEREO[key]


def reused_stereo_terms(
    geometry: SceneGeometry, config: StereoCameraConfig, gt: GroundTruthImage
) -> dict[str, np.ndarray] | None:
    """:func:`sim.render.simulate_stereo`'s per-pixel terms (``in_right``, ``unshadowed``,
    ``not_grazing`` (H, W) bool, ``grey`` (H, W) uint8) with only the pixels that may differ from
    the bin's own computed (module docstring); None where that cannot be known: the geometry does
    not say where its parts are, or ``gt`` is not its render (it differs from the bin's render
    where no part can be)."""
    changed = _changed(geometry, config.left)
    if changed is None:
        return None
    bg, mask = changed
    image = bg.image
    if not (((gt.depth == image.depth) | mask).all() and ((gt.instance == image.instance) | mask).all()
            and ((gt.normal == image.normal).all(axis=-1) | mask).all()):  # fmt: skip
        return None
    stereo = stereo_background(config, geometry.bin_part)
    right_mask = instance_footprint(config.right, geometry.instance_boxes - config.right_origin).reshape(-1)
    through_part = np.where(stereo.right_pixel >= 0, right_mask[np.maximum(stereo.right_pixel, 0)], True)
    shadow = mask | stereo.seams | through_part  # the right-camera rays to cast
    terms = {k: np.array(getattr(stereo, k)) for k in ("in_right", "unshadowed", "not_grazing", "grey")}
    rays = pixel_rays(config.left)
    if shadow.any():
        idx = np.flatnonzero(shadow)
        depth = gt.depth.reshape(-1)[idx]
        x, y = rays["x"].reshape(-1)[idx], rays["y"].reshape(-1)[idx]
        right = right_rays(config, depth, x, y)
        hit = np.isfinite(depth)
        in_right = hit & (right["u"] >= -0.5) & (right["u"] < config.left.width - 0.5)
        t, _, _ = geometry.cast(config.right_origin, right["unit"])
        terms["in_right"].reshape(-1)[idx] = in_right
        terms["unshadowed"].reshape(-1)[idx] = hit & (np.abs(t - right["dist"]) < config.shadow_tolerance_m)
    if mask.any():
        idx = np.flatnonzero(mask)
        normal = gt.normal.reshape(-1, 3)[idx]
        not_grazing, grey = surface_terms(config, gt.depth.reshape(-1)[idx], gt.instance.reshape(-1)[idx], normal,
                                          rays["unit"].reshape(-1, 3)[idx])  # fmt: skip
        terms["not_grazing"].reshape(-1)[idx] = not_grazing
        terms["grey"].reshape(-1)[idx] = grey
    return terms
