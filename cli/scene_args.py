"""``SceneArgs``: the scene-reading flags of every command that takes scene paths.

Flags: ``--fx --fy --cx --cy`` (pinhole K, pixels; all four together), ``--pixel-size-m``
(telecentric; ``--cx --cy`` optional), ``--width --height`` (image size for projecting an
unorganized cloud; default: pinhole ``2 cx + 1`` x ``2 cy + 1``, telecentric: just covering the
cloud), ``--depth-scale-m`` (metres per count of a 16-bit PNG, or per unit of a float depth TIFF
or PLY/PCD coordinates), ``--apply-link`` (Ensenso ``Link`` -> ``T_world_camera``), ``--capture``
(base name or index of one capture in a multi-capture file camera).

Embed it in a command's tyro dataclass without a prefix, so the flags read as above::

    from typing import Annotated
    import tyro
    from cli.scene_args import SceneArgs

    @dataclass
    class SampleArgs:
        paths: tyro.conf.Positional[list[Path]]
        scene: Annotated[SceneArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneArgs)

    options = args.scene.read_options()   # -> store.read.ReadOptions, or ConfigError naming the flag
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from store.camera import Camera, PinholeCamera, TelecentricCamera
from store.errors import ConfigError
from store.read import ReadOptions

_PINHOLE_FLAGS = ("fx", "fy", "cx", "cy")


@dataclass
class SceneArgs:
    """How to read scene files whose camera or units the file does not state."""

    fx: float | None = None
    """Pinhole focal length in x, pixels (give --fx --fy --cx --cy together)."""
    fy: float | None = None
    """Pinhole focal length in y, pixels."""
    cx: float | None = None
    """Principal point column, pixels (pinhole; optional for telecentric)."""
    cy: float | None = None
    """Principal point row, pixels (pinhole; optional for telecentric)."""
    pixel_size_m: float | None = None
    """Telecentric camera: metres per pixel in x and y (instead of --fx --fy)."""
    width: int | None = None
    """Image width for projecting an unorganized cloud (organized data keeps its own size)."""
    height: int | None = None
    """Image height for projecting an unorganized cloud."""
    depth_scale_m: float | None = None
    """Metres per depth unit: per count of a 16-bit PNG (0.001 = mm), per unit of a float depth TIFF or cloud."""
    apply_link: bool = False
    """Set the world pose of an Ensenso file camera from its Link."""
    capture: str | None = None
    """One capture of a multi-capture Ensenso file camera: its base name or index."""

    def read_options(self) -> ReadOptions:
        """The :class:`ReadOptions` these flags describe; :class:`ConfigError` on a bad combination."""
        camera, fit_view = self._camera()
        capture: str | int | None = self.capture
        if isinstance(capture, str) and capture.isdigit():
            capture = int(capture)
        if self.depth_scale_m is not None and not self.depth_scale_m > 0:
            raise ConfigError(f"--depth-scale-m: must be positive, got {self.depth_scale_m}")
        return ReadOptions(camera, self.depth_scale_m, self.apply_link, capture, fit_view)

    def _camera(self) -> tuple[Camera | None, bool]:
        for name in (*_PINHOLE_FLAGS, "pixel_size_m", "depth_scale_m"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ConfigError(f"--{name.replace('_', '-')}: must be a finite number, got {value}")
        given = [name for name in _PINHOLE_FLAGS if getattr(self, name) is not None]
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise ConfigError(f"--{name}: must be a positive integer, got {value}")
        if self.pixel_size_m is not None:
            if self.fx is not None or self.fy is not None:
                raise ConfigError("--pixel-size-m (telecentric) cannot be combined with --fx/--fy (pinhole)")
            if not self.pixel_size_m > 0:
                raise ConfigError(f"--pixel-size-m: must be positive, got {self.pixel_size_m}")
            if (self.width is None) != (self.height is None):
                raise ConfigError("--width and --height go together")
            fit = self.width is None
            return TelecentricCamera(
                self.width or 1, self.height or 1, self.pixel_size_m, self.cx or 0.0, self.cy or 0.0
            ), fit and self.cx is None and self.cy is None
        if not given:
            if self.width is not None or self.height is not None:
                raise ConfigError("--width/--height need a camera (--fx --fy --cx --cy or --pixel-size-m)")
            return None, False
        missing = [f"--{name}" for name in _PINHOLE_FLAGS if getattr(self, name) is None]
        if missing:
            raise ConfigError(f"pinhole camera: {', '.join(missing)} missing (give --fx --fy --cx --cy together)")
        assert self.fx is not None and self.fy is not None and self.cx is not None and self.cy is not None
        for name in ("fx", "fy"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"--{name}: must be positive, got {getattr(self, name)}")
        width = self.width or max(1, round(2 * self.cx + 1))
        height = self.height or max(1, round(2 * self.cy + 1))
        return PinholeCamera(width, height, self.fx, self.fy, self.cx, self.cy), False
