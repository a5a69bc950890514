"""The points of the cloud inside the executed gripper's swept volume (the Picks tab's red points)."""

from __future__ import annotations

import numpy as np

from annotator.physics import physics_hints, swept_volume_mask
from model.approach import four_dof_poses
from tests.annotator.synthetic import BOX_HALF_M, BOX_TOP_M, GRIPPER, box_scene, two_box_scene


def _pose(closing: tuple[float, float, float]) -> np.ndarray:
    """The 4-DoF pose (straight down the view axis) at the top centre of the box."""
    return four_dof_poses(np.array([[0.0, 0.0, BOX_TOP_M]]), np.array([closing]))[0]


def test_a_finger_through_the_neighbouring_part_shows_collision_points():
    scene = two_box_scene()
    points = scene.valid_points()
    across_x = _pose((1.0, 0.0, 0.0))  # the +x finger comes down on the neighbour
    mask = swept_volume_mask(points, across_x, 2 * BOX_HALF_M[0], GRIPPER)
    assert mask.sum() >= 3
    hit = points[mask]
    assert np.all(hit[:, 0] > BOX_HALF_M[0])  # on the neighbour, none on the box between the jaws
    hints = physics_hints(points, across_x, 2 * BOX_HALF_M[0], (0.0, 0.0), GRIPPER)
    assert mask.sum() == hints.finger_points + hints.approach_points  # what the hints count


def test_a_grasp_in_free_space_shows_none():
    scene = two_box_scene()
    across_y = _pose((0.0, 1.0, 0.0))  # fingers beside the box's y faces: nothing there but the floor far below
    assert swept_volume_mask(scene.valid_points(), across_y, 2 * BOX_HALF_M[1], GRIPPER).sum() == 0
    lone = box_scene(0)
    across_x = _pose((1.0, 0.0, 0.0))
    assert swept_volume_mask(lone.valid_points(), across_x, 2 * BOX_HALF_M[0], GRIPPER).sum() == 0
