"""The committed sample scenes: one per part, readable by the real readers, small enough to ship."""

from __future__ import annotations

import numpy as np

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
