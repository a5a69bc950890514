"""The sampler's configuration: :class:`SamplerConfig` (its checks, its JSON form)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

from store.errors import ConfigError, check_fields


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
