"""Voxel grids for collision tests."""

from __future__ import annotations

import numpy as np
import trimesh

from sim.bin import STANDARD_BIN
from sim.occupancy import BIN_VOXEL, FREE, SHARED_VOXEL, HeapGrid, ObjectGrid
from tests.sim.conftest import pose

BOX = trimesh.creation.box(extents=(0.04, 0.02, 0.01))


def test_object_grid_holds_the_solid_and_one_voxel_more():
    grid = ObjectGrid.from_mesh(BOX, 0.002)
    inside = np.array([[0.0, 0.0, 0.0], [0.019, 0.009, 0.004]])
    near = np.array([[0.0, 0.0, 0.0055]])  # within one voxel of the top face
    outside = np.array([[0.0, 0.0, 0.01], [0.03, 0.0, 0.0], [1.0, 1.0, 1.0]])
    assert grid.hits(inside).all() and grid.hits(near).all() and not grid.hits(outside).any()
    assert abs(len(grid.solid_points) * 0.002**3 - BOX.volume) < 0.2 * BOX.volume
    np.testing.assert_array_equal(
        grid.hits_t(np.concatenate([inside, outside]).T), grid.hits(np.concatenate([inside, outside]))
    )


def test_heap_grid_knows_which_part_is_where_and_the_bin():
    grid_obj = ObjectGrid.from_mesh(BOX, 0.002)
    poses = np.array([pose(0.0, 0.0, 0.05), pose(0.0, 0.02, 0.05), pose(0.1, 0.0, 0.05)])
    grid = HeapGrid.build(STANDARD_BIN, grid_obj, poses, 0.002)
    labels = grid.lookup(np.array([[0.0, -0.005, 0.05], [0.0, 0.025, 0.05], [0.1, 0.0, 0.05], [0.0, 0.010, 0.05]]))
    assert labels.tolist() == [0, 1, 2, SHARED_VOXEL]
    assert grid.lookup(np.array([[0.0, 0.0, -0.005], [0.5, 0.0, -0.05], [0.0, 0.0, 0.12]])).tolist() == [
        BIN_VOXEL,
        BIN_VOXEL,
        FREE,
    ]
    wall = [STANDARD_BIN.inner_length_m / 2 + 0.005, 0.0, 0.1]
    assert grid.lookup(np.array([wall]))[0] == BIN_VOXEL
    np.testing.assert_array_equal(
        grid.lookup_t(np.array([wall, [0.0, 0.0, 0.12]]).T), grid.lookup(np.array([wall, [0.0, 0.0, 0.12]]))
    )
