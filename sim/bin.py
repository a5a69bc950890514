"""The bin: a box with four walls and a base sloping down towards the middle.

The paper put its parts "in a bin with a convex base", which "made them concentrated in the
middle with higher stacks"; this base does that: four planar facets rise from the centre of the
floor to ``base_rise_m`` at the walls (an inverted flat pyramid).

Frame: the world frame is the bin frame, metres, origin at the lowest point of the floor (its
centre), z up (gravity is -z), x along the bin's length.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import trimesh

from sim.parts import CollisionShape
from store.errors import ConfigError


@dataclass(frozen=True)
class BinConfig:
    """Bin geometry, metres: inside length (x) and width (y), wall height above the floor's centre,
    wall and floor thickness, and how far the floor rises from its centre to the walls."""

    inner_length_m: float
    inner_width_m: float
    wall_height_m: float
    wall_thickness_m: float
    floor_thickness_m: float
    base_rise_m: float

    def __post_init__(self) -> None:
        for key, value in asdict(self).items():
            if not np.isfinite(value) or value < 0 or (value == 0 and key != "base_rise_m"):
                raise ConfigError(f"bin: {key} must be a positive number, got {value!r}")
        if self.base_rise_m >= self.wall_height_m:
            raise ConfigError(
                f"bin: base_rise_m ({self.base_rise_m}) must be below wall_height_m ({self.wall_height_m})"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BinConfig:
        return cls(**{k: float(v) for k, v in data.items()})

    def floor_height(self, xy: np.ndarray) -> np.ndarray:
        """Height of the floor's top surface at (..., 2) points inside the bin -> (...) metres."""
        xy = np.asarray(xy, dtype=np.float64)
        a, b = self.inner_length_m / 2, self.inner_width_m / 2
        return self.base_rise_m * np.maximum(np.abs(xy[..., 0]) / a, np.abs(xy[..., 1]) / b)

    def facets(self) -> list[np.ndarray]:
        """Four (6, 3) vertex sets, each a convex wedge of the floor (top triangle + bottom)."""
        a, b, h, t = self.inner_length_m / 2, self.inner_width_m / 2, self.base_rise_m, self.floor_thickness_m
        corners = np.array([[a, b], [-a, b], [-a, -b], [a, -b]])
        out = []
        for k in range(4):  # four facets
            c0, c1 = corners[k], corners[(k + 1) % 4]
            top = np.array([[0, 0, 0], [*c0, h], [*c1, h]], dtype=np.float64)
            bottom = top.copy()
            bottom[:, 2] = -t
            out.append(np.vstack([top, bottom]))
        return out

    def walls(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Four walls as (half extents (3,), centre (3,)) boxes."""
        a, b, w = self.inner_length_m / 2, self.inner_width_m / 2, self.wall_thickness_m
        z0, z1 = -self.floor_thickness_m, self.wall_height_m
        zc, hz = (z0 + z1) / 2, (z1 - z0) / 2
        return [
            (np.array([w / 2, b + w, hz]), np.array([a + w / 2, 0, zc])),
            (np.array([w / 2, b + w, hz]), np.array([-a - w / 2, 0, zc])),
            (np.array([a, w / 2, hz]), np.array([0, b + w / 2, zc])),
            (np.array([a, w / 2, hz]), np.array([0, -b - w / 2, zc])),
        ]

    def collision_shapes(self) -> list[CollisionShape]:
        """The bin as convex shapes in the world frame (for the physics engine)."""
        shapes = [CollisionShape("mesh", vertices=v) for v in self.facets()]
        shapes += [CollisionShape("box", tuple(half), tuple(centre)) for half, centre in self.walls()]  # type: ignore[arg-type]
        return shapes

    def mesh(self, table: bool = True) -> trimesh.Trimesh:
        """The bin as one triangle mesh in the world frame (for rendering and ground truth), standing
        on a 2 m x 2 m table top (``table``) so that the camera sees a floor around it."""
        pieces = [trimesh.convex.convex_hull(v) for v in self.facets()]
        if table:
            z = -self.floor_thickness_m - 0.005
            pieces.append(
                trimesh.creation.box(
                    extents=(2.0, 2.0, 0.01), transform=trimesh.transformations.translation_matrix((0, 0, z))
                )
            )
        pieces += [
            trimesh.creation.box(extents=2 * half, transform=trimesh.transformations.translation_matrix(centre))
            for half, centre in self.walls()
        ]
        mesh = trimesh.util.concatenate(pieces)
        assert isinstance(mesh, trimesh.Trimesh)
        return mesh


#: A plastic bin of the size the paper's heaps of 20-25 parts fill (inside 400 x 300 mm, 150 mm deep).
STANDARD_BIN = BinConfig(
    inner_length_m=0.40,
    inner_width_m=0.30,
    wall_height_m=0.15,
    wall_thickness_m=0.012,
    floor_thickness_m=0.02,
    base_rise_m=0.025,
)
