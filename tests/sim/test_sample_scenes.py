"""The committed sample scenes: one per part, readable by the real readers, small enough to ship."""

from __future__ import annotations

import shlex

import numpy as np
import pytest

from cli.main import main as binpick
from sim.ground_truth import read_ground_truth
from sim.parts import PROCEDURAL
from store.read import find_scenes, read_scene
from tests.sim.conftest import ROOT

FOLDER = ROOT / "sample_scenes"


def test_there_is_a_pinhole_and_a_telecentric_scene_per_part_and_the_folder_is_small():
    names = {p.name for p in find_scenes(FOLDER)}
    assert names == {f"{part}-00000{suffix}.tif" for part in PROCEDURAL for suffix in ("", "_top")}
    total = sum(p.stat().st_size for p in FOLDER.iterdir() if p.is_file())
    assert total <= 25 * 1024 * 1024


def test_every_sample_scene_loads_and_matches_its_ground_truth():
    for part in PROCEDURAL:
        path = FOLDER / f"{part}-00000.tif"
        scene = read_scene(path)
        gt = read_ground_truth(path)
        assert scene.source.format == "pointmap-tiff" and scene.camera == gt.camera.left
        assert gt.part["name"] == part and 20 <= gt.count <= 25
        np.testing.assert_allclose(scene.T_world_camera, gt.T_world_camera, atol=1e-12)
        assert 0.6 < scene.valid_fraction < 0.95
        top = read_scene(FOLDER / gt.extra["telecentric"]["scene"])
        assert top.source.format == "telecentric-tiff" and top.camera.model == "telecentric"


def _documented_command() -> list[str]:
    """The regeneration command of sample_scenes/README.md, as arguments after ``binpick``."""
    lines = [line.strip() for line in (FOLDER / "README.md").read_text().splitlines()]
    commands = [line for line in lines if line.startswith("binpick synth ")]
    assert len(commands) == 1, "README.md documents one regeneration command"
    return shlex.split(commands[0])[1:]


def _with_flag(args: list[str], flag: str, values: list[str]) -> list[str]:
    """``args`` with the values of ``flag`` (up to the next flag) replaced by ``values``."""
    start = args.index(flag) + 1
    stop = next((k for k in range(start, len(args)) if args[k].startswith("--")), len(args))
    return [*args[:start], *values, *args[stop:]]


@pytest.mark.slow
def test_the_documented_command_regenerates_a_sample_scene_byte_for_byte(tmp_path, capsys):
    # one part is enough: each part's scenes draw from (seed, part, index) only
    args = _with_flag(_with_flag(_documented_command(), "--out", [str(tmp_path)]), "--part", ["channel"])
    assert binpick([*args, "--quiet"]) == 0
    capsys.readouterr()
    made = sorted(p.name for p in tmp_path.iterdir())
    assert made and all(name.startswith("channel") for name in made)
    for name in made:
        assert (tmp_path / name).read_bytes() == (FOLDER / name).read_bytes(), f"{name} differs from sample_scenes/"
