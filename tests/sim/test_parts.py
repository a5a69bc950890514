"""Procedural parts and user meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from model.gripper import Gripper
from model.grippers import default_gripper_file
from sim.parts import PROCEDURAL, get_part, load_mesh_part
from store.errors import ConfigError


@pytest.mark.parametrize("name", sorted(PROCEDURAL))
def test_procedural_parts_are_closed_metric_and_centred(name):
    part = PROCEDURAL[name]()
    assert part.mesh.is_watertight
    assert part.mesh.volume > 0
    np.testing.assert_allclose(part.mesh.center_mass, 0.0, atol=1e-9)
    extent = part.mesh.extents.max()
    assert 0.03 < extent < 0.2, "metres, sized for a 60 mm gripper"
    assert part.wide == (name in ("flange", "channel"))
    assert part.collision, "needs collision shapes for the physics"


def test_wide_parts_are_grasped_across_a_width_near_the_stroke_and_small_ones_across_far_less():
    # "wide" is the width the gripper closes across (sim.parts docstring): near the default 60 mm
    # stroke for the wide parts (so they can be grasped across it), at most 30 mm for the small ones
    gripper = Gripper.load(default_gripper_file())
    for name in PROCEDURAL:
        part = PROCEDURAL[name]()
        width = part.meta["grasp_width_m"]
        if part.wide:
            assert 0.75 * gripper.opening_max_m <= width < gripper.opening_max_m, name
        else:
            assert width <= 0.5 * gripper.opening_max_m, name


def test_a_user_mesh_in_millimetres_becomes_metres(tmp_path):
    box = trimesh.creation.box(extents=(40.0, 20.0, 10.0))  # millimetres, as CAD exports
    path = tmp_path / "block.stl"
    box.export(path)
    part = load_mesh_part(path, "mm")
    np.testing.assert_allclose(sorted(part.mesh.extents), [0.01, 0.02, 0.04], rtol=1e-6)
    assert part.name == "block" and part.source == str(path)
    assert all(s.kind == "mesh" and len(s.vertices) >= 4 for s in part.collision)
    hull_points = np.concatenate([s.vertices for s in part.collision])
    assert np.all(np.abs(hull_points) <= part.mesh.extents / 2 + 1e-9), "pieces stay inside the part's box"


def test_a_mesh_in_the_wrong_units_is_refused_with_the_file_named(tmp_path):
    path = tmp_path / "big.obj"
    trimesh.creation.box(extents=(400.0, 200.0, 100.0)).export(path)
    with pytest.raises(ConfigError, match=r"big\.obj.*wrong units"):
        load_mesh_part(path, "m")


def test_unknown_part_names_and_units_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="--part"):
        get_part("sprocket")
    path = tmp_path / "p.ply"
    trimesh.creation.box(extents=(1, 1, 1)).export(path)
    with pytest.raises(ConfigError, match="--units"):
        load_mesh_part(path, "furlong")
