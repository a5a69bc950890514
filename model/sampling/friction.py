"""The friction-cone test of contact pairs (step 3 of :mod:`model.sampling`), on the sampler's
own pairs and on candidates from anywhere."""

from __future__ import annotations

import numpy as np

from model.sampling.config import SamplerConfig
from model.sampling.edges import detect_edges, unit_vectors
from model.sampling.pairs import nearest_pixel
from store.candidates import Candidates
from store.errors import ConfigError
from store.scene import Scene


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
    normals = unit_vectors(edge_map.gradient_at(np.stack([cols, rows], axis=1))).reshape(-1, 2, 2)
    # the 3D stroke as the sampler has it: the contact pixels lifted with their depth (the stored
    # contacts where a contact pixel has no depth)
    uv = candidates.contacts_uv.astype(np.float64)
    z = scene.depth[rows, cols].astype(np.float64).reshape(-1, 2)
    lifted = scene.camera.lift(uv, np.where(z > 0, z, 1.0))
    ok = scene.valid[rows, cols].reshape(-1, 2)[..., None]
    contacts_m = np.where(ok, lifted, candidates.contacts_m.astype(np.float64))
    return friction_cone_angles(candidates.contacts_uv, normals, contacts_m)
