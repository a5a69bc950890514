"""Where contacts may lie: :class:`RegionOfInterest` (pixel polygons and / or a camera-frame box)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from store.errors import ConfigError
from store.scene import Scene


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
