"""Guards for real depth: a working depth range, and candidates no gripper should be sent to.

Real stereo depth has outliers metres behind the scene, specks in front of it, and surfaces that
are no part of the heap (a calibration plate on the bins, the bins' rims). ``binpick sample``,
``predict`` and ``serve`` all run the same guards, on by default, and report what they did:

1. **Working volume.** Unless both bounds are given (``depth_min_m`` / ``depth_max_m`` of the
   sampler), it is estimated from the scene's valid points (inside the region of interest when
   there is one): the *support plane* is the farthest plane facing the camera (within
   ``support_max_slope_deg``) that holds at least ``support_min_fraction`` of the points and has
   at most ``support_max_behind`` of them farther than it (:func:`fit_support_plane`): the bin's
   floor has only outliers behind it, a plate lying on the bins has the whole heap behind it. The
   working volume is what lies from ``below_support_m`` below that plane to ``max_height_m``
   above it (default: the gripper's largest opening); depth outside it is no depth to the
   sampler (no contact and no edge on it). Its depth range is reported.
2. **On the support**: candidates whose centre lies less than ``min_center_height_m`` above the
   support plane (the jaws would close on the floor itself: its seams, a wall meeting it).
   **Narrow** candidates: contacts less than ``min_width_px`` apart in the image (a pair picked
   from depth noise along a viewing ray).
3. **Stroke tilt**: the closing direction leaves the image plane by more than
   ``max_stroke_tilt_deg`` (the two contacts lie one behind the other along the view).
4. **Approach tilt**: a predicted approach more than ``max_tilt_deg`` from the camera's view axis
   is turned, on the plane perpendicular to the stroke, towards the view axis until it is
   ``max_tilt_deg`` (never an approach from behind the surface; :func:`model.approach.clamp_tilt`).

Candidates failing 2 or 3 are dropped, counted per reason (:class:`GuardReport` ``dropped``:
``on_support``, ``narrow``, ``stroke_tilt``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from model.gripper import Gripper
from model.sampling import EdgeMap, RegionOfInterest, SamplerConfig, sample_with_edges
from store.candidates import Candidates
from store.errors import ConfigError, check_fields
from store.scene import Scene


@dataclass(frozen=True)
class GuardConfig:
    """What the real-depth guards allow (module docstring); no camera or gripper in it."""

    enabled: bool = True
    """Run the guards (``--guards.no-enabled`` turns them off: nothing estimated, nothing dropped)."""
    max_height_m: float | None = None
    """How far above the support plane the working range reaches (m); None: the gripper's largest opening
    (a part the gripper can close on stands at most about that much above what it lies on; it keeps the
    plate lying 100 mm above the real N35 bins' floors out), or for a synthetic heap (a scene with a
    ground-truth sidecar) :data:`SYNTHETIC_HEAP_HEIGHT_M`, since its parts are stacked far higher."""
    below_support_m: float = 0.015
    """How far below the support plane the working range reaches (m): depth noise, a sloped floor."""
    min_center_height_m: float = 0.01
    """Candidates whose centre lies less than this (m) above the support plane are dropped: the jaws
    would close on the support itself (a floor's seams, a wall meeting it, its shadows)."""
    min_width_px: float = 4.0
    """Candidates whose contacts are closer than this in the image (pixels) are dropped."""
    max_stroke_tilt_deg: float = 45.0
    """Candidates whose closing direction leaves the image plane by more than this (degrees) are dropped."""
    max_tilt_deg: float = 45.0
    """A predicted approach tilted more than this (degrees) from the view axis is turned back to it."""
    support_tolerance_m: float = 0.01
    """Points this close to a plane (m) lie on it."""
    support_min_fraction: float = 0.05
    """The support plane holds at least this fraction of the points."""
    support_max_behind: float = 0.1
    """At most this fraction of the points lies farther than the support plane."""
    support_max_slope_deg: float = 10.0
    """The support plane's normal is within this angle (degrees) of the view axis (a camera looking
    down into the bin; tilted planes through a heap's tops hold many points of a sparse stereo cloud)."""

    def __post_init__(self) -> None:
        def fail(name: str, what: str) -> None:
            raise ConfigError(f"guards: {name} must be {what}, got {getattr(self, name)!r}")

        if not isinstance(self.enabled, bool):
            fail("enabled", "true or false")
        for name in ("max_height_m", "support_tolerance_m", "min_width_px", "min_center_height_m"):
            value = getattr(self, name)
            if value is None and name == "max_height_m":
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                fail(name, "a positive number")
        value = self.below_support_m
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
            fail("below_support_m", "a number of metres >= 0")
        for name in ("max_stroke_tilt_deg", "max_tilt_deg", "support_max_slope_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < 90:
                fail(name, "an angle in (0, 90) degrees")
        for name in ("support_min_fraction", "support_max_behind"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < 1:
                fail(name, "a fraction in (0, 1)")

    def with_heap_height(self, height_m: float | None) -> GuardConfig:
        """These guards for a scene whose heap reaches ``height_m`` (m) above its support (a synthetic
        heap's: :func:`store.synthetic.heap_height_m`): ``max_height_m`` set to it when none is given;
        unchanged when one is, or when ``height_m`` is None (a real scene)."""
        if self.max_height_m is not None or height_m is None:
            return self
        return replace(self, max_height_m=height_m)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GuardConfig:
        check_fields(data, cls, "guards")
        return cls(**data)


@dataclass(frozen=True)
class SupportPlane:
    """A plane ``normal . p = offset`` (camera frame, metres), ``normal`` unit and facing the camera
    (``offset < 0``); ``inliers``: the fraction of the fitted points on it, ``behind``: farther than it;
    ``depth_m``: (nearest, farthest) depth of its points."""

    normal: tuple[float, float, float]
    offset: float
    inliers: float
    behind: float
    depth_m: tuple[float, float]

    def height(self, points: np.ndarray) -> np.ndarray:
        """(...,) signed height (m) above the plane, towards the camera, of points (..., 3)."""
        return np.asarray(points, np.float64) @ np.asarray(self.normal) - self.offset

    def to_dict(self) -> dict[str, Any]:
        return {
            "normal": [round(x, 5) for x in self.normal],
            "offset_m": round(self.offset, 5),
            "inliers": round(self.inliers, 4),
            "behind": round(self.behind, 4),
            "depth_m": [round(x, 4) for x in self.depth_m],
        }


@dataclass
class GuardReport:
    """What the guards did on one scene (JSON: :meth:`to_dict`)."""

    enabled: bool
    depth_range_m: tuple[float, float] | None = None
    range_source: str = "none"
    """'given', 'estimated', 'given+estimated' (one bound given) or 'none' (no support plane found, or off)."""
    support: SupportPlane | None = None
    height_range_m: tuple[float, float] | None = None
    """Heights (m) above the support plane the working volume spans."""
    note: str | None = None
    candidates_in: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: {"on_support": 0, "narrow": 0, "stroke_tilt": 0})
    tilt_clamped: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "enabled": self.enabled,
            "depth_range_m": None if self.depth_range_m is None else [round(x, 4) for x in self.depth_range_m],
            "range_source": self.range_source,
            "support": None if self.support is None else self.support.to_dict(),
            "height_range_m": None if self.height_range_m is None else [round(x, 4) for x in self.height_range_m],
            "note": self.note,
            "candidates_in": self.candidates_in,
            "dropped": dict(self.dropped),
            "tilt_clamped": self.tilt_clamped,
        }


def guard_line(guards: dict[str, Any], approach: bool = True) -> str:
    """A :meth:`GuardReport.to_dict` in a few words on one line (``approach``: with the tilt count)."""
    rng = guards["depth_range_m"]
    if not guards["enabled"]:
        return "guards off" + (f", depth {rng[0]:.3f}-{rng[1]:.3f} m given" if rng else "")
    where = f"depth {rng[0]:.3f}-{rng[1]:.3f} m {guards['range_source']}" if rng else "no depth range"
    dropped = ", ".join(f"{v} {k}" for k, v in guards["dropped"].items())
    tilt = f", tilt limited {guards['tilt_clamped']}" if approach else ""
    note = f" ({guards['note']})" if guards.get("note") else ""
    return f"guards: {where}{note}, dropped {dropped} of {guards['candidates_in']}{tilt}"


# --- 1: the working depth range -------------------------------------------------------------------


#: points the support-plane fit uses at most (a regular subsample of larger clouds)
SUPPORT_FIT_POINTS = 100_000


def fit_support_plane(points: np.ndarray, config: GuardConfig) -> SupportPlane | None:
    """The support plane of points (N, 3) (camera frame, metres), or None when there is none.

    The farthest depth level (bins of twice ``support_tolerance_m``) holding at least
    ``support_min_fraction`` of the points is the support (far outliers are scattered over metres
    and never hold that many; a plate on top of the heap is nearer than the floor); a plane is
    fitted to the points around it by least squares, a few rounds on its inliers, its slope kept
    within ``support_max_slope_deg`` (else the level plane at their median depth), and refused when
    more than ``support_max_behind`` of the points lie farther than it. Deterministic: above
    :data:`SUPPORT_FIT_POINTS` points, every k-th one is used (the fit's shares and depths are
    statistics of the cloud; a regular subsample keeps them and saves most of the time).
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1) & (p[:, 2] > 0)]
    if len(p) > SUPPORT_FIT_POINTS:
        p = p[:: math.ceil(len(p) / SUPPORT_FIT_POINTS)]
    if len(p) < 3:
        return None
    tol = config.support_tolerance_m
    z = p[:, 2]
    width = 2 * tol
    lo = float(z.min())
    index = np.floor((z - lo) / width).astype(np.int64)
    counts = np.bincount(index)
    dense = np.flatnonzero(counts >= config.support_min_fraction * len(p))
    if dense.size == 0:
        return None
    level = lo + (dense[-1] + 0.5) * width  # the farthest dense level
    on = np.abs(z - level) <= 1.5 * tol
    cos_slope = math.cos(math.radians(config.support_max_slope_deg))
    n, d = np.array([0.0, 0.0, -1.0]), -float(np.median(z[on]))
    for _ in range(4):
        centroid = p[on].mean(axis=0)
        _, _, vt = np.linalg.svd(p[on] - centroid, full_matrices=False)
        n_new = vt[2] if vt[2] @ centroid < 0 else -vt[2]
        if -n_new[2] < cos_slope:
            break
        n, d = n_new, float(n_new @ centroid)
        refined = np.abs(p @ n - d) <= tol
        if refined.sum() < 3:
            break
        on = refined
    h = p @ n - d
    on = np.abs(h) <= tol
    behind = float(np.mean(h < -tol))
    if behind > config.support_max_behind or on.sum() < 3:
        return None
    z_on = p[on, 2]
    return SupportPlane(
        normal=(float(n[0]), float(n[1]), float(n[2])),
        offset=d,
        inliers=float(on.mean()),
        behind=behind,
        depth_m=(float(np.percentile(z_on, 1)), float(np.percentile(z_on, 99))),
    )


def working_volume(
    scene: Scene,
    config: GuardConfig,
    opening_max_m: float,
    given_min_m: float | None = None,
    given_max_m: float | None = None,
    fit_mask: np.ndarray | None = None,
) -> tuple[np.ndarray | None, GuardReport]:
    """Where the gripper may work in ``scene``: the given depth bounds, the rest estimated (module docstring).

    opening_max_m: the gripper's largest opening, the height above the support plane when
    ``config.max_height_m`` is None; given_min_m / given_max_m: depth bounds (m) given by the
    user (the sampler applies them itself); fit_mask: (H, W) bool pixels to fit the support plane
    to (e.g. the region of interest), besides valid depth.

    Returns ((H, W) bool pixels whose point lies between ``below_support_m`` below and the height
    above the support plane, or None: no restriction beyond the given bounds; the report). With
    both bounds given nothing is estimated; with none found (``report.note`` says so) only the
    given bounds apply. ``report.depth_range_m`` is the depth range the sampler works in.
    """
    report = GuardReport(enabled=config.enabled)
    given = (
        float(given_min_m) if given_min_m is not None else None,
        float(given_max_m) if given_max_m is not None else None,
    )
    if given[0] is not None and given[1] is not None:
        report.depth_range_m, report.range_source = (given[0], given[1]), "given"
        return None, report
    if not config.enabled:
        return None, report
    use = scene.valid if fit_mask is None else scene.valid & fit_mask
    points = scene.point_map()
    plane = fit_support_plane(points[use], config)
    if plane is None:
        report.note = "no support plane found: no working depth range estimated"
        if given != (None, None):
            report.depth_range_m = (given[0] or 0.0, given[1] if given[1] is not None else math.inf)
            report.range_source = "given"
        return None, report
    height = config.max_height_m if config.max_height_m is not None else float(opening_max_m)
    with np.errstate(invalid="ignore"):
        h = plane.height(points)
        inside = scene.valid & (h >= -config.below_support_m) & (h <= height)
        if given[0] is not None:
            inside &= scene.depth >= given[0]
        if given[1] is not None:
            inside &= scene.depth <= given[1]
    z = scene.depth[inside]
    if z.size == 0:
        raise ConfigError("guards: no depth lies in the working range; give --depth-min-m and --depth-max-m")
    report.depth_range_m = (float(z.min()), float(z.max()))
    report.height_range_m = (-float(config.below_support_m), float(height))
    report.range_source = "estimated" if given == (None, None) else "given+estimated"
    report.support = plane
    return inside, report


def in_working_volume(report: GuardReport, points_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """(N,) bool: points (N, 3) (camera frame, metres) inside the report's working volume (depth
    range and height above the support), grown by ``margin_m`` (metres, >= 0) on every side."""
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise ValueError(f"margin_m: expected a finite number of metres >= 0, got {margin_m!r}")
    p = np.asarray(points_m, np.float64).reshape(-1, 3)
    ok = np.ones(len(p), bool)
    if report.depth_range_m is not None:
        ok &= (p[:, 2] >= report.depth_range_m[0] - margin_m) & (p[:, 2] <= report.depth_range_m[1] + margin_m)
    if report.support is not None and report.height_range_m is not None:
        h = report.support.height(p)
        lo, hi = report.height_range_m
        ok &= (h >= lo - margin_m - 1e-9) & (h <= hi + margin_m + 1e-9)
    return ok


# --- 2 and 3: candidates ----------------------------------------------------------------------------


def stroke_tilt_deg(candidates: Candidates) -> np.ndarray:
    """(N,) degrees by which each closing direction leaves the image plane."""
    return np.degrees(np.arcsin(np.clip(np.abs(candidates.closing_m[:, 2]), 0.0, 1.0)))


def filter_candidates(candidates: Candidates, config: GuardConfig, report: GuardReport) -> Candidates:
    """The candidates that pass guards 2 and 3 (order kept); counts go into ``report``.

    ``report`` is :func:`working_volume`'s: with a support plane, candidates whose centre lies less
    than ``min_center_height_m`` above it are dropped too (``on_support``)."""
    report.candidates_in = len(candidates)
    if not config.enabled or len(candidates) == 0:
        return candidates
    low = np.zeros(len(candidates), bool)
    if report.support is not None:
        low = report.support.height(candidates.center_m.astype(np.float64)) < config.min_center_height_m
    narrow = ~low & (candidates.width_px < config.min_width_px)
    tilted = ~low & ~narrow & (stroke_tilt_deg(candidates) > config.max_stroke_tilt_deg)
    report.dropped = {"on_support": int(low.sum()), "narrow": int(narrow.sum()), "stroke_tilt": int(tilted.sum())}
    keep = ~(low | narrow | tilted)
    return candidates if keep.all() else candidates.subset(np.flatnonzero(keep))


# --- 4: the approach ----------------------------------------------------------------------------------


def tilt_deg(approach: np.ndarray) -> np.ndarray:
    """(N,) degrees between unit approach directions (N, 3) and the camera's view axis +z."""
    return np.degrees(np.arccos(np.clip(np.asarray(approach, np.float64)[:, 2], -1.0, 1.0)))


# --- all together -------------------------------------------------------------------------------------


def guarded_sample(
    scene: Scene,
    gripper: Gripper,
    sampler: SamplerConfig,
    guards: GuardConfig,
    roi: RegionOfInterest | None = None,
    timings: dict[str, float] | None = None,
) -> tuple[Candidates, EdgeMap, GuardReport]:
    """Sample ``scene`` inside its working volume and drop the candidates guards 2 and 3 refuse.

    The sampler's ``depth_min_m`` / ``depth_max_m`` are the given bounds of the working range
    (:func:`working_volume`); the region of interest, when given, is also where the support plane
    is fitted. ``guards.max_height_m`` is used as given: the caller, which knows where the scene
    came from, sets a synthetic heap's (:meth:`GuardConfig.with_heap_height`). The candidates'
    ``sampler`` record gains ``"guards"`` (the configuration and the working range), so a change
    of guard is a change of sampler parameters.
    """
    roi_mask = roi.mask(scene) if roi is not None else None
    working, report = working_volume(
        scene, guards, gripper.opening_max_m, sampler.depth_min_m, sampler.depth_max_m, roi_mask
    )
    candidates, edges = sample_with_edges(scene, gripper, sampler, roi, timings, working)
    candidates = filter_candidates(candidates, guards, report)
    record = {"config": guards.to_dict(), "depth_range_m": report.to_dict()["depth_range_m"]}
    candidates = replace(candidates, sampler={**candidates.sampler, "guards": record})
    return candidates, edges, report
