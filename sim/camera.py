"""The simulated Ensenso-like stereo camera: typed configuration and the named real-sensor presets.

The depth image is the left rectified camera's (as an Ensenso point map is). The right camera sits
``baseline_m`` along the left camera's +x axis with the same orientation (rectified pair); it is
used only to decide where stereo matching could see a point (the stereo shadow).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from store.camera import PinholeCamera
from store.errors import ConfigError


@dataclass(frozen=True)
class StereoCameraConfig:
    """A rectified stereo pair and its depth artefacts.

    left: rectified left camera (the depth image's camera).
    right_cx: principal point column of the rectified right camera (fx, fy, cy as the left).
    baseline_m: distance between the camera centres along the left camera's x axis.
    disparity_noise_px: standard deviation of the disparity error; depth noise grows as
        z^2 / (f * baseline) * this.
    disparity_step_px: disparity quantisation (Ensenso stores disparities in 1/16 px).
    hole_rate: expected number of small random holes per million pixels.
    hole_radius_px: (min, max) radius of those holes.
    grazing_limit_deg: no depth where the surface is seen at a grazing angle beyond this
        (angle between the surface normal and the viewing ray).
    shadow_tolerance_m: a point counts as seen by the right camera when its first hit along the
        right camera's ray lies within this distance of the point.
    name: the preset's name, kept in each scene's ground truth.
    """

    left: PinholeCamera
    right_cx: float
    baseline_m: float
    disparity_noise_px: float
    disparity_step_px: float
    hole_rate: float
    hole_radius_px: tuple[int, int]
    grazing_limit_deg: float
    shadow_tolerance_m: float
    name: str

    def __post_init__(self) -> None:
        for key in ("baseline_m", "disparity_step_px", "shadow_tolerance_m"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"stereo camera {self.name}: {key} must be positive, got {getattr(self, key)!r}")
        for key in ("disparity_noise_px", "hole_rate"):
            if not getattr(self, key) >= 0:
                raise ConfigError(f"stereo camera {self.name}: {key} must be >= 0, got {getattr(self, key)!r}")
        lo, hi = self.hole_radius_px
        if not 0 < lo <= hi:
            raise ConfigError(
                f"stereo camera {self.name}: hole_radius_px must be 0 < min <= max, got {self.hole_radius_px}"
            )
        if not 0 < self.grazing_limit_deg <= 90:
            raise ConfigError(
                f"stereo camera {self.name}: grazing_limit_deg must be in (0, 90], got {self.grazing_limit_deg}"
            )

    @property
    def right(self) -> PinholeCamera:
        c = self.left
        return PinholeCamera(c.width, c.height, c.fx, c.fy, self.right_cx, c.cy)

    @property
    def right_origin(self) -> np.ndarray:
        """(3,) right camera centre in the left camera frame, metres."""
        return np.array([self.baseline_m, 0.0, 0.0])

    def depth_sigma_m(self, depth_m: np.ndarray) -> np.ndarray:
        """Standard deviation of the depth error at ``depth_m`` (...), metres: z^2 / (f B) sigma_d."""
        z = np.asarray(depth_m, dtype=np.float64)
        return z * z / (self.left.fx * self.baseline_m) * self.disparity_noise_px

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["left"] = self.left.to_dict()
        d["hole_radius_px"] = list(self.hole_radius_px)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StereoCameraConfig:
        d = dict(data)
        left = dict(d.pop("left"))
        left.pop("model", None)
        d["hole_radius_px"] = tuple(int(x) for x in d["hole_radius_px"])
        return cls(left=PinholeCamera(**left), **d)


#: The real Ensenso N35 (serial 150457) capture in ``../shared/data/real/ensenso_n35_bins/`` (its
#: ``13126031178767_150457_calib.json``): ``Calibration/Stereo/Left/Camera`` (column-major) gives
#: f = 1473.914 px, cx = 451.200, cy = 511.833 for the 1280x1024 rectified left image;
#: ``Calibration/Stereo/Right/Camera`` gives cx = 868.969; ``Calibration/Stereo/Baseline`` is
#: 101.9996 mm. The numbers are copied here; the real file is never read at run time.
#: The artefact parameters (noise, holes) are this project's choice for a textured-projector N35.
ENSENSO_N35_150457 = StereoCameraConfig(
    left=PinholeCamera(
        width=1280,
        height=1024,
        fx=1473.9142376137713,
        fy=1473.9142376137713,
        cx=451.19978888033916,
        cy=511.8326416836587,
    ),
    right_cx=868.9686229752722,
    baseline_m=0.10199958506475623,
    disparity_noise_px=0.15,
    disparity_step_px=1.0 / 16.0,
    hole_rate=40.0,
    hole_radius_px=(1, 4),
    grazing_limit_deg=80.0,
    shadow_tolerance_m=0.0015,
    name="ensenso-n35-150457",
)

#: Named presets for ``binpick synth --camera``.
CAMERAS: dict[str, StereoCameraConfig] = {ENSENSO_N35_150457.name: ENSENSO_N35_150457}


def get_camera(name: str) -> StereoCameraConfig:
    if name not in CAMERAS:
        raise ConfigError(f"--camera: unknown camera {name!r}; choose from {', '.join(CAMERAS)}")
    return CAMERAS[name]
