"""``ReadOptions``: what a user can tell a reader that the file itself does not say."""

from __future__ import annotations

import math
from dataclasses import dataclass

from store.camera import Camera, PinholeCamera, TelecentricCamera
from store.errors import ConfigError


@dataclass(frozen=True)
class ReadOptions:
    """Options shared by every scene reader; all default to "take it from the file".

    camera: intrinsics to use instead of (or where the file has none) the file's own: a
        :class:`PinholeCamera` (K) or a :class:`TelecentricCamera` (pixel size). Its width and
        height are used only where the file has no image size of its own (an unorganized point
        cloud projected to a depth image); organized data keeps the file's size.
    depth_scale_m: metres per unit of a depth image: per count of a 16-bit PNG (0.001 for mm,
        0.001 / 32 for ROBI), or per unit of a one-channel float TIFF (1.0 for metres, the
        default for pinhole depth; 0.001 for millimetres, the default for telecentric renders).
    apply_link: set ``T_world_camera`` of an Ensenso file camera from its ``Link`` (camera to
        the link target, e.g. a robot or workspace frame); without it the camera frame is the world.
    capture: which capture of a multi-capture source: its base name (``<timestamp>_<serial>``) or
        its index in name order; ``None`` means all (``read_scenes``) or the first (``read_scene``).
        Single-capture formats ignore it.
    fit_view: for an unorganized cloud seen through a telecentric camera, choose the image size
        and principal point so the image just covers the cloud (only ``pixel_size_m`` is used).
    """

    camera: Camera | None = None
    depth_scale_m: float | None = None
    apply_link: bool = False
    capture: str | int | None = None
    fit_view: bool = False

    def __post_init__(self) -> None:
        if self.camera is not None and not isinstance(self.camera, PinholeCamera | TelecentricCamera):
            raise ConfigError(f"camera: expected PinholeCamera or TelecentricCamera, got {type(self.camera).__name__}")
        if self.depth_scale_m is not None and not (math.isfinite(self.depth_scale_m) and self.depth_scale_m > 0):
            raise ConfigError(f"depth_scale_m: must be a positive finite number, got {self.depth_scale_m!r}")
        if isinstance(self.capture, int) and self.capture < 0:
            raise ConfigError(f"capture: index must be >= 0, got {self.capture}")
