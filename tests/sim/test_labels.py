"""Ground-truth labels: feasibility from the meshes, and the stage-2 approach label."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from model.sampling import candidates_from_contacts
from sim.camera import ENSENSO_N35_150457
from sim.labels import REASONS, LabelConfig, SceneLabeller, gripper_volume
from sim.synth import ViewConfig, camera_pose, capture
from store.camera import PinholeCamera
from tests.sim.conftest import pose

# the N35 at a quarter of its resolution: labels do not depend on the pixel count, tests run faster
_N35 = ENSENSO_N35_150457
CAMERA = dataclasses.replace(
    _N35,
    left=PinholeCamera(320, 256, _N35.left.fx / 4, _N35.left.fy / 4, _N35.left.cx / 4, _N35.left.cy / 4),
    right_cx=_N35.right_cx / 4,
)


def _scene(part, poses, tilt_deg=0.0, seed=0):
    rng = np.random.default_rng(seed)
    T_world_camera = camera_pose(CAMERA, ViewConfig(tilt_max_deg=tilt_deg), rng)
    return capture(part, None, np.array(poses), CAMERA, T_world_camera, rng)


def _across_walls(synth, instance=0):
    """A candidate across a channel's two outer walls at their top edges (channel opening up)."""
    gt = synth.gt
    half_width, top = gt.mesh.bounds[1, 1], gt.mesh.bounds[1, 2]
    c_obj = np.array([[0.0, -half_width, top], [0.0, half_width, top]])
    T = gt.T_camera_object[instance]
    c = c_obj @ T[:3, :3].T + T[:3, 3]
    return candidates_from_contacts(c[None], gt.camera.left, "test", 0.012)


def test_flat_part_alone_gets_a_feasible_label_pointing_straight_up(channel_part, gripper):
    synth = _scene(channel_part, [pose(0, 0, 0.1)], tilt_deg=3.0, seed=4)
    labels = SceneLabeller(synth.gt, gripper, LabelConfig()).label(_across_walls(synth))
    assert labels.feasible[0], REASONS[labels.reason[0]]
    v = labels.approach_v[0]
    assert np.linalg.norm(v) == pytest.approx(gripper.approach_length_m)
    up = synth.gt.up_camera
    assert np.degrees(np.arccos(v @ up / np.linalg.norm(v))) < 1.0
    assert labels.feasible_4dof[0]


def test_a_finger_in_a_neighbour_makes_the_grasp_infeasible(channel_part, gripper):
    # the right finger (8 mm thick, 5 mm clearance outside the wall) overlaps a channel beside it
    alone = _scene(channel_part, [pose(0, 0, 0.1)])
    crowded = _scene(channel_part, [pose(0, 0, 0.1), pose(0, 0.056, 0.1)])
    apart = _scene(channel_part, [pose(0, 0, 0.1), pose(0, 0.09, 0.1)])
    config = LabelConfig()
    results = {
        name: SceneLabeller(s.gt, gripper, config).label(_across_walls(s))
        for name, s in [("alone", alone), ("crowded", crowded), ("apart", apart)]
    }
    assert results["alone"].feasible[0] and results["apart"].feasible[0]
    assert not results["crowded"].feasible[0]
    assert REASONS[results["crowded"].reason[0]] == "collision"
    assert not results["crowded"].feasible_4dof[0]


def test_a_neighbour_above_one_side_tilts_the_approach_away_from_it(channel_part, gripper):
    # a channel held crosswise above, beside the grasp, blocks the straight approach, not a tilted one
    target = pose(0, 0, 0.1)
    blocker = pose(-0.024, 0.0, 0.165, yaw=np.pi / 2)
    synth = _scene(channel_part, [target, blocker])
    labels = SceneLabeller(synth.gt, gripper, LabelConfig()).label(_across_walls(synth))
    assert labels.feasible[0], REASONS[labels.reason[0]]
    assert not labels.feasible_4dof[0]
    assert labels.tilt_deg[0] > 5.0
    # tilted away from the blocker (at -x in the world): the tip of v leans towards +x
    v_world = synth.gt.T_world_camera[:3, :3] @ labels.approach_v[0]
    assert v_world[0] > 0


def test_contacts_on_two_parts_are_not_one_grasp(channel_part, gripper):
    synth = _scene(channel_part, [pose(0, -0.03, 0.1), pose(0, 0.03, 0.1)])
    gt = synth.gt
    top = gt.mesh.bounds[1, 2]
    # from the outer wall of the first channel to the outer wall of the second (55 mm)
    c_world = np.array([[0.0, -0.03 - 0.025, 0.1 + top], [0.0, 0.03 + 0.025, 0.1 + top]])
    T_cw = np.linalg.inv(gt.T_world_camera)
    c = c_world @ T_cw[:3, :3].T + T_cw[:3, 3]
    labels = SceneLabeller(gt, gripper, LabelConfig()).label(
        candidates_from_contacts(c[None], gt.camera.left, "t", 0.012)
    )
    assert REASONS[labels.reason[0]] in ("not_one_part", "no_touch")
    assert not labels.feasible[0]


def test_a_pair_along_the_channel_is_too_wide_for_the_gripper(channel_part, gripper):
    synth = _scene(channel_part, [pose(0, 0, 0.1)])
    gt = synth.gt
    top = gt.mesh.bounds[1, 2]
    c_obj = np.array([[-0.075, 0.0, top - 0.001], [0.075, 0.0, top - 0.001]])
    T = gt.T_camera_object[0]
    c = c_obj @ T[:3, :3].T + T[:3, 3]
    labels = SceneLabeller(gt, gripper, LabelConfig()).label(
        candidates_from_contacts(c[None], gt.camera.left, "t", 0.012)
    )
    assert not labels.feasible[0]


def test_judge_accepts_the_label_and_rejects_an_approach_through_the_neighbour(channel_part, gripper):
    target = pose(0, 0, 0.1)
    blocker = pose(-0.024, 0.0, 0.165, yaw=np.pi / 2)
    synth = _scene(channel_part, [target, blocker])
    labeller = SceneLabeller(synth.gt, gripper, LabelConfig())
    cand = _across_walls(synth)
    labels = labeller.label(cand)
    assert labeller.judge(cand, labels.approach_v)["success"][0]
    straight = np.array([[0.0, 0.0, -gripper.approach_length_m]])
    verdict = labeller.judge(cand, straight)
    assert not verdict["success"][0]
    assert REASONS[verdict["reason"][0]] == "collision"


def test_gripper_volume_fills_fingers_and_palm(gripper):
    points, side = gripper_volume(gripper, LabelConfig())
    spacing = LabelConfig().point_spacing_m
    fingers = points[side != 0]
    assert np.all(
        np.abs(fingers[side[side != 0] > 0, 0] - gripper.finger_thickness_m / 2)
        <= gripper.finger_thickness_m / 2 + 1e-12
    )
    assert np.all(fingers[side[side != 0] < 0, 0] <= 0)
    assert points[:, 2].max() == pytest.approx(LabelConfig().insertion_m)
    # neighbouring lattice points are never farther apart than the spacing
    xs = np.unique(np.round(points[side == 0, 0], 9))
    assert np.diff(xs).max() <= spacing + 1e-9


def test_a_tilted_wide_part_needs_the_tilted_approach(channel_part, gripper):
    # a channel rolled 25 degrees about its length: its wall tops differ in height by about 21 mm,
    # so fingers closing horizontally (4-DoF) miss the lower wall; closing along the tilt works
    T = pose(0, 0, 0.1)
    roll = np.deg2rad(25.0)
    T[:3, :3] = [[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]]
    synth = _scene(channel_part, [T])
    labeller = SceneLabeller(synth.gt, gripper, LabelConfig())
    cand = _across_walls(synth)
    labels = labeller.label(cand)
    assert labels.feasible[0], REASONS[labels.reason[0]]
    assert labels.tilt_deg[0] == pytest.approx(25.0, abs=6.0)
    assert labeller.judge(cand, labels.approach_v)["success"][0]
    four = labeller.judge(cand, np.array([[0.0, 0.0, -gripper.approach_length_m]]))
    assert not four["success"][0] and not labels.feasible_4dof[0]
    assert REASONS[four["reason"][0]] in ("no_touch", "not_one_part", "contact_off_part", "not_antipodal", "width")


def test_a_grasp_that_succeeds_only_straight_down_is_feasible_and_feasible_4dof(channel_part, gripper):
    # contact 2 measured 22 mm down the right wall's outer face (as depth at an edge can show it): the
    # stroke tilts about 24 degrees, so the fingers closing along it fail, but a 4-DoF gripper coming
    # straight down closes horizontally across both walls and holds the channel
    synth = _scene(channel_part, [pose(0, 0, 0.1)])
    gt = synth.gt
    half_width, top = gt.mesh.bounds[1, 1], gt.mesh.bounds[1, 2]
    T = gt.T_camera_object[0]
    c_obj = np.array([[0.0, -half_width, top], [0.0, half_width, top - 0.022]])
    cand = candidates_from_contacts((c_obj @ T[:3, :3].T + T[:3, 3])[None], gt.camera.left, "t", 0.012)
    labels = SceneLabeller(gt, gripper, LabelConfig()).label(cand)
    assert labels.feasible_4dof[0] and labels.feasible[0] and REASONS[labels.reason[0]] == "feasible"
    assert not labels.feasible_6dof[0] and REASONS[labels.reason_6dof[0]] != "feasible"  # its reason is kept
    # the stage-2 target is the straight-down approach, the only one that succeeds
    np.testing.assert_allclose(labels.approach_v[0], [0.0, 0.0, -gripper.approach_length_m])


def test_a_grasp_far_from_the_centre_of_mass_of_a_long_part_fails_the_torque_check(channel_part, gripper):
    # a 150 mm steel channel (about 0.47 kg) held across its walls 65 mm from its middle: gravity's
    # torque about the contact line (about 0.3 N m) is more than the fingers' torsional friction holds
    synth = _scene(channel_part, [pose(0, 0, 0.1)])
    gt = synth.gt
    half_width, top = gt.mesh.bounds[1, 1], gt.mesh.bounds[1, 2]
    T = gt.T_camera_object[0]
    pairs = np.array([[[x, -half_width, top], [x, half_width, top]] for x in (0.0, 0.065)])
    cand = candidates_from_contacts(pairs @ T[:3, :3].T + T[:3, 3], gt.camera.left, "t", 0.012)
    labeller = SceneLabeller(gt, gripper, LabelConfig())
    assert 0.4 < labeller.mass_kg < 0.55
    labels = labeller.label(cand)
    assert labels.feasible[0], REASONS[labels.reason[0]]
    assert not labels.feasible[1]
    assert REASONS[labels.reason[1]] == "torque" and REASONS[labels.reason_4dof[1]] == "torque"
    # a light part (a tenth of the density) held at the same place holds
    light = dataclasses.replace(gt, part={**gt.part, "density_kg_m3": 780.0})
    assert SceneLabeller(light, gripper, LabelConfig()).label(cand).feasible[1]


def test_a_grasp_across_a_wide_part_tilted_30_degrees_needs_the_perpendicular_approach(gripper):
    # the blind flange (52 mm across, 16 mm rim) tilted 30 degrees: its rims lie 26 mm apart in
    # height, so a horizontal closing line (4-DoF, straight down) cannot hold both; closing along
    # the tilted stroke with the approach perpendicular to it does
    from sim.parts import make_flange

    flange = make_flange()
    T = pose(0, 0, 0.1)
    tilt = np.deg2rad(30.0)
    T[:3, :3] = [[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]]
    synth = _scene(flange, [T])
    gt = synth.gt
    radius, top = gt.mesh.bounds[1, 1], gt.mesh.bounds[1, 2]
    c_obj = np.array([[0.0, -radius, top - 0.004], [0.0, radius, top - 0.004]])
    T_co = gt.T_camera_object[0]
    cand = candidates_from_contacts((c_obj @ T_co[:3, :3].T + T_co[:3, 3])[None], gt.camera.left, "t", 0.012)
    labeller = SceneLabeller(gt, gripper, LabelConfig())
    labels = labeller.label(cand)
    assert labels.feasible_6dof[0] and labels.feasible[0], REASONS[labels.reason_6dof[0]]
    assert not labels.feasible_4dof[0]
    assert labels.tilt_deg[0] == pytest.approx(30.0, abs=6.0)
    assert labeller.judge(cand, labels.approach_v)["success"][0]
    four = labeller.judge(cand, np.array([[0.0, 0.0, -gripper.approach_length_m]]))
    assert not four["success"][0]
    assert REASONS[four["reason"][0]] in ("no_touch", "not_one_part", "contact_off_part", "not_antipodal", "width")
