"""A logged pose against the candidates: within the position and angle tolerances, or not; poses made candidates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from annotator.pick_match import MatchConfig, candidates_from_poses, match_poses
from model.approach import four_dof_poses
from store.errors import ConfigError
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene


def turned(T: np.ndarray, degrees: float) -> np.ndarray:
    """``T`` turned about its own approach (z) axis."""
    a = math.radians(degrees)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ Rz
    return out


def test_tolerances_in_position_and_closing_angle():
    scene = box_scene(0)
    c = box_candidates(scene).subset(np.array([0]))
    T = four_dof_poses(c.center_m.astype(np.float64), c.closing_m)[0]
    shifted = [T.copy() for _ in range(2)]
    shifted[0][:3, 3] += (0.004, 0.0, 0.0)
    shifted[1][:3, 3] += (0.006, 0.0, 0.0)
    poses = np.stack([T, turned(T, 180.0), turned(T, 10.0), turned(T, 30.0), *shifted])
    m = match_poses(c, poses, MatchConfig(position_m=0.005, angle_deg=15.0))
    assert m.index.tolist() == [0, 0, 0, -1, 0, -1]  # the jaws are symmetric: 180° is the same grasp
    assert m.distance_m[4] == pytest.approx(0.004, abs=1e-6) and math.isinf(m.distance_m[5])


def test_a_pose_made_a_candidate_gets_the_id_its_sampled_twin_has():
    scene = box_scene(0)
    c = box_candidates(scene)
    T = four_dof_poses(c.center_m.astype(np.float64), c.closing_m)
    made = candidates_from_poses(scene, T, c.width_m, GRIPPER)
    assert np.array_equal(made.ids, c.ids)
    assert np.allclose(made.contacts_uv, c.contacts_uv, atol=0.01)


def test_bad_tolerances_are_refused():
    with pytest.raises(ConfigError, match="position"):
        MatchConfig(position_m=0.0)
    with pytest.raises(ConfigError, match="angle"):
        MatchConfig(angle_deg=120.0)
