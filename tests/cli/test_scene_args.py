"""SceneArgs: flags -> ReadOptions, embedded without a prefix, bad combinations named."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import pytest
import tyro

from cli.scene_args import SceneArgs
from store.camera import PinholeCamera, TelecentricCamera
from store.errors import ConfigError


@dataclass
class Command:
    paths: tyro.conf.Positional[list[Path]]
    scene: Annotated[SceneArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneArgs)


def options(*argv: str):
    return tyro.cli(Command, args=["scene.tiff", *argv]).scene.read_options()


def test_no_flags_means_everything_from_the_file():
    opts = options()
    assert opts.camera is None and opts.depth_scale_m is None and not opts.apply_link and opts.capture is None


def test_pinhole_flags_give_a_pinhole_camera_sized_from_the_principal_point():
    opts = options("--fx", "500", "--fy", "501", "--cx", "319.5", "--cy", "239.5")
    assert opts.camera == PinholeCamera(640, 480, 500.0, 501.0, 319.5, 239.5)
    opts = options("--fx", "500", "--fy", "501", "--cx", "10", "--cy", "10", "--width", "64", "--height", "48")
    assert (opts.camera.width, opts.camera.height) == (64, 48)


def test_telecentric_flags_fit_the_view_unless_a_size_is_given():
    opts = options("--pixel-size-m", "0.0005")
    assert isinstance(opts.camera, TelecentricCamera) and opts.fit_view
    opts = options("--pixel-size-m", "0.0005", "--width", "100", "--height", "80", "--cx", "50", "--cy", "40")
    assert opts.camera == TelecentricCamera(100, 80, 0.0005, 50.0, 40.0) and not opts.fit_view


def test_other_flags_pass_through():
    opts = options("--depth-scale-m", "0.001", "--apply-link", "--capture", "2")
    assert opts.depth_scale_m == 0.001 and opts.apply_link and opts.capture == 2
    assert options("--capture", "13126031178767_150457").capture == "13126031178767_150457"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--fx", "500", "--fy", "500"], "--cx, --cy missing"),
        (["--pixel-size-m", "0.001", "--fy", "3"], "cannot be combined"),
        (["--pixel-size-m", "0"], "--pixel-size-m: must be positive"),
        (["--pixel-size-m", "0.001", "--width", "10"], "--width and --height go together"),
        (["--fx", "-1", "--fy", "1", "--cx", "1", "--cy", "1"], "--fx: must be positive"),
        (["--width", "5", "--height", "5"], "need a camera"),
        (["--depth-scale-m", "0"], "--depth-scale-m"),
    ],
)
def test_bad_combinations_raise_config_error_naming_the_flag(argv, message):
    with pytest.raises(ConfigError, match=message):
        options(*argv)
