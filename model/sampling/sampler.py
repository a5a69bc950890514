"""The sampler's entry points: steps 1 to 4 of :mod:`model.sampling` on one scene."""

from __future__ import annotations

import time

import numpy as np

from model.gripper import Gripper
from model.sampling.config import SamplerConfig
from model.sampling.contacts import canonical_closing
from model.sampling.edges import EdgeMap, detect_edges, local_background, usable_depth
from model.sampling.friction import friction_cone_angles
from model.sampling.pairs import find_pairs, nearest_pixel
from model.sampling.roi import RegionOfInterest
from model.sampling.suppression import suppress_duplicates
from store.candidates import Candidates, candidate_ids
from store.scene import Scene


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
