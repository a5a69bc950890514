"""Grasp rectangles (Jiang et al.; the paper's Fig. 3) and the Cornell 4-vertex layout.

A rectangle is ``(x, y, z, ψ, w, d)``: the grasp centre (camera frame, metres, with its pixel),
the rotation ψ of the closing direction in the image (from +u towards +v, wrapped to
[-π/2, π/2) like ``Candidates.angle_rad``), the opening width ``w`` and the finger (jaw) size
``d``, both in pixels.

Cornell layout (``../shared/data/real/README.md``): 4 vertices ``(x = column, y = row)``; the
edge from vertex 0 to vertex 1 is the closing direction (its length is ``w``), the edge from 1 to
2 is the jaw (its length is ``d``). With ``e = (cos ψ, sin ψ)`` and ``p = (-sin ψ, cos ψ)``::

    v0 = c - w/2 e - d/2 p,  v1 = c + w/2 e - d/2 p,  v2 = c + w/2 e + d/2 p,  v3 = c - w/2 e + d/2 p
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from store.camera import Camera
from store.candidates import Candidates, candidate_ids
from store.errors import SceneFormatError


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Angles of undirected lines, wrapped to [-π/2, π/2)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    return (a + np.pi / 2) % np.pi - np.pi / 2


@dataclass(frozen=True, eq=False)
class GraspRectangles:
    """N grasp rectangles on one image.

    center_uv: (N, 2) float64 pixels; center_m: (N, 3) float64 camera frame, metres (x, y, z);
    angle_rad: (N,) ψ in [-π/2, π/2); width_px: (N,) w; finger_px: (N,) d.
    """

    center_uv: np.ndarray
    center_m: np.ndarray
    angle_rad: np.ndarray
    width_px: np.ndarray
    finger_px: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.center_uv)
        want = {"center_uv": (n, 2), "center_m": (n, 3), "angle_rad": (n,), "width_px": (n,), "finger_px": (n,)}
        for name, shape in want.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"GraspRectangles.{name}: expected shape {shape}, got {np.shape(getattr(self, name))}")

    def __len__(self) -> int:
        return len(self.center_uv)

    @property
    def closing_uv(self) -> np.ndarray:
        """(N, 2) unit closing direction in the image."""
        return np.stack([np.cos(self.angle_rad), np.sin(self.angle_rad)], axis=1)

    def contacts_uv(self) -> np.ndarray:
        """(N, 2, 2) the ends of the closing axis, centre -/+ w/2 along ψ."""
        half = (self.width_px / 2)[:, None] * self.closing_uv
        return np.stack([self.center_uv - half, self.center_uv + half], axis=1)


def rectangles_from_candidates(candidates: Candidates) -> GraspRectangles:
    """The rectangle of each candidate: centre = ``center_uv`` / ``center_m``, w = ``width_px``."""
    return GraspRectangles(
        center_uv=candidates.center_uv.astype(np.float64),
        center_m=candidates.center_m.astype(np.float64),
        angle_rad=candidates.angle_rad.astype(np.float64),
        width_px=candidates.width_px.astype(np.float64),
        finger_px=candidates.finger_px.astype(np.float64),
    )


def candidates_from_rectangles(
    rects: GraspRectangles,
    camera: Camera,
    scene_id: str,
    contact_depth_m: np.ndarray | None = None,
    sampler: dict | None = None,
) -> Candidates:
    """Candidates whose contacts are the ends of each rectangle's closing axis.

    contact_depth_m: optional (N, 2) depth of the two contacts; by default both take the
    rectangle's centre depth, so ``rectangles_from_candidates`` gives ``rects`` back exactly.
    Quality is 0 (unknown); ids follow :func:`store.candidates.candidate_ids`.
    """
    n = len(rects)
    uv = rects.contacts_uv()
    z = np.repeat(rects.center_m[:, 2:3], 2, axis=1) if contact_depth_m is None else np.asarray(contact_depth_m)
    if z.shape != (n, 2):
        raise ValueError(f"contact_depth_m: expected ({n}, 2), got {z.shape}")
    contacts_m = camera.lift(uv, z)
    center_m = contacts_m.mean(axis=1)
    center_uv = camera.project(center_m) if contact_depth_m is not None else rects.center_uv
    return Candidates(
        ids=candidate_ids(scene_id, uv),
        contacts_uv=uv.astype(np.float32),
        contacts_m=contacts_m.astype(np.float32),
        center_uv=np.asarray(center_uv, np.float32),
        center_m=center_m.astype(np.float32),
        angle_rad=wrap_angle(rects.angle_rad).astype(np.float32),
        width_m=np.linalg.norm(contacts_m[:, 1] - contacts_m[:, 0], axis=1).astype(np.float32),
        width_px=np.asarray(rects.width_px, np.float32),
        finger_px=np.asarray(rects.finger_px, np.float32),
        quality=np.zeros(n, np.float32),
        scene_id=scene_id,
        sampler=dict(sampler or {"source": "rectangles"}),
    )


# --- Cornell layout ------------------------------------------------------------------------------


def rectangles_to_cornell(rects: GraspRectangles) -> np.ndarray:
    """(N, 4, 2) float64 vertices (x = column, y = row) in the Cornell order."""
    e = rects.closing_uv
    p = np.stack([-e[:, 1], e[:, 0]], axis=1)
    hw, hd = (rects.width_px / 2)[:, None] * e, (rects.finger_px / 2)[:, None] * p
    c = rects.center_uv
    return np.stack([c - hw - hd, c + hw - hd, c + hw + hd, c - hw + hd], axis=1)


def rectangles_from_cornell(vertices: np.ndarray, camera: Camera, depth_m: np.ndarray) -> GraspRectangles:
    """Rectangles from (N, 4, 2) Cornell vertices; ``depth_m`` (N,) gives each centre's z.

    A quadrilateral that is not exactly a rectangle gets its mean centre, the mean lengths of its
    two closing edges (w) and two jaw edges (d), and the mean direction of its closing edges.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[1:] != (4, 2):
        raise ValueError(f"vertices: expected (N, 4, 2), got {v.shape}")
    center = v.mean(axis=1)
    closing = (v[:, 1] - v[:, 0]) + (v[:, 2] - v[:, 3])
    width = (np.linalg.norm(v[:, 1] - v[:, 0], axis=1) + np.linalg.norm(v[:, 2] - v[:, 3], axis=1)) / 2
    finger = (np.linalg.norm(v[:, 2] - v[:, 1], axis=1) + np.linalg.norm(v[:, 3] - v[:, 0], axis=1)) / 2
    z = np.broadcast_to(np.asarray(depth_m, dtype=np.float64), (len(v),))
    return GraspRectangles(
        center_uv=center,
        center_m=camera.lift(center, z),
        angle_rad=wrap_angle(np.arctan2(closing[:, 1], closing[:, 0])),
        width_px=width,
        finger_px=finger,
    )


def read_cornell(path: Path | str) -> np.ndarray:
    """Read a Cornell rectangle file (4 lines ``x y`` per rectangle) -> (N, 4, 2) float64.

    Rectangles with a NaN vertex (they occur in the Cornell files) are dropped. Raises
    :class:`SceneFormatError` naming the file and line on a malformed file.
    """
    path = Path(path)
    try:
        numbered = [(k + 1, line) for k, line in enumerate(path.read_text().splitlines()) if line.strip()]
    except (OSError, UnicodeDecodeError) as error:
        raise SceneFormatError(f"{path}: cannot read rectangle file ({error})") from None
    if len(numbered) % 4:
        raise SceneFormatError(f"{path}: {len(numbered)} vertex lines, expected a multiple of 4")
    values = np.empty((len(numbered), 2))
    for k, (number, line) in enumerate(numbered):  # lines of a text file, not pixels
        parts = line.split()
        try:
            if len(parts) != 2:
                raise ValueError
            values[k] = [float(parts[0]), float(parts[1])]
        except ValueError:
            raise SceneFormatError(f"{path}:{number}: expected 'x y', got {line.strip()!r}") from None
    rects = values.reshape(-1, 4, 2)
    return rects[np.isfinite(rects).all(axis=(1, 2))]


def write_cornell(path: Path | str, vertices: np.ndarray) -> None:
    """Write (N, 4, 2) vertices in the Cornell layout (4 lines ``x y`` per rectangle)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
    np.savetxt(Path(path), v, fmt="%.4f")
