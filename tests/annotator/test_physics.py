from __future__ import annotations

import math

import numpy as np

from annotator.grasps import SamplerQualityScorer, build_scene_grasps
from annotator.physics import COLLISION_POINTS
from model.approach import four_dof_poses
from model.sampling import SamplerConfig, sample_candidates
from model.sampling import contact_friction_angles as friction_angles
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene


def grasps():
    scene = box_scene(0)
    return build_scene_grasps(scene, box_candidates(scene), SamplerQualityScorer(GRIPPER), GRIPPER)


def test_a_grasp_across_the_box_passes_every_check():
    g = grasps()
    h = g.hints(5, SamplerQualityScorer(GRIPPER), six_dof=False)  # the row nearest the middle
    assert h.width_in_range and h.in_friction_cone
    assert max(h.friction_angle_rad) < math.radians(10)
    assert h.closing_points > 100 and h.finger_points < COLLISION_POINTS and h.approach_points < COLLISION_POINTS
    assert h.problems() == [] and h.contradiction("feasible") is None
    assert 0 < h.clearance_m <= 0.03


def test_a_grasp_wider_than_the_stroke_on_the_floor_is_flagged():
    g = grasps()
    wide = int(np.flatnonzero(g.candidates.width_m > GRIPPER.opening_max_m)[0])
    h = g.hints(wide, SamplerQualityScorer(GRIPPER), six_dof=False)
    assert not h.width_in_range
    assert h.finger_points >= COLLISION_POINTS  # fingers 40 mm out from the centre sink into the floor
    message = h.contradiction("feasible")
    assert message and "outside the stroke" in message and "finger collides" in message
    assert h.contradiction("infeasible") is None


def test_friction_angles_across_the_box_are_small_and_pushing_from_inside_is_large():
    g = grasps()
    c = g.candidates.subset(np.arange(1, 6))
    assert np.all(friction_angles(g.scene, c) < math.radians(20))  # near the corners the gradient tilts
    uv = c.contacts_uv.copy()
    uv[:, 1] = 2 * uv[:, 0] - uv[:, 1]  # contact 2 mirrored to the far side of contact 1: closing points outwards
    outwards = type(c)(**{**c.arrays(), "contacts_uv": uv}, scene_id=c.scene_id)
    # the mirrored contact lies on the floor, 50 mm below the box's top: the 3D stroke the test uses (as
    # the sampler's width test) leaves the image plane by ~49 deg, so "outwards" is 180 - 49 deg, not ~180
    assert np.all(friction_angles(g.scene, outwards)[:, 0] > math.radians(120))


def test_the_hints_friction_angles_are_the_samplers_own_test():
    scene = box_scene(1)
    sampled = sample_candidates(scene, GRIPPER, SamplerConfig())
    assert len(sampled) > 0
    angles = friction_angles(scene, sampled)
    assert np.all(angles <= GRIPPER.friction_half_angle_rad + 1e-6)  # every sampled grasp passes in the app too
    quality = 1.0 - angles.max(axis=1) / GRIPPER.friction_half_angle_rad  # the sampler's quality, from the same normals
    assert np.allclose(quality, sampled.quality, atol=1e-5)


def test_four_dof_pose_approaches_along_the_view_axis_with_x_along_closing():
    g = grasps()
    T = four_dof_poses(g.candidates.center_m, g.candidates.closing_m)
    assert np.allclose(T[:, :3, 2], (0, 0, 1))
    assert np.allclose(np.abs(T[:, 0, 0]), 1.0, atol=1e-6)  # the box grasps close along x
    assert np.allclose(np.einsum("nij,nik->njk", T[:, :3, :3], T[:, :3, :3]), np.eye(3), atol=1e-9)


def test_fingers_that_can_reach_past_the_contacts_do_not_collide_but_a_wall_beside_them_does():
    g = grasps()
    h = g.hints(5, SamplerQualityScorer(GRIPPER), six_dof=False)
    assert h.finger_reach_m >= GRIPPER.finger_depth_m - 1e-9  # 50 mm of free space down to the floor
    scene = g.scene
    raised = scene.depth.copy()
    cols = np.flatnonzero(raised[scene.height // 2] < 0.78)
    raised[:, cols.max() + 2 : cols.max() + 40] = 0.752  # a ledge 2 mm below the box top beside it
    from store.scene import Scene

    ledge = Scene(depth=raised, valid=scene.valid, camera=scene.camera, source=scene.source)
    g2 = build_scene_grasps(ledge, g.candidates, SamplerQualityScorer(GRIPPER), GRIPPER)
    h2 = g2.hints(5, SamplerQualityScorer(GRIPPER), six_dof=False)
    assert h2.finger_points >= COLLISION_POINTS and h2.finger_reach_m < 0.005
    assert "finger collides" in (h2.contradiction("feasible") or "")
    assert h2.clearance_m == 0.0


def test_hint_wording():
    from annotator.physics import points, reach_text

    assert points(1) == "1 point" and points(0) == "0 points" and points(7) == "7 points"
    assert reach_text(-0.012) == "fingers stop 12 mm short of the grasp centre"
    assert reach_text(0.03) == "fingers reach 30 mm past the grasp centre"
