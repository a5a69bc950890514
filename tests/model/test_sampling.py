"""Antipodal sampling on synthetic depth: boxes, gaps, holes, normals, ROI, determinism, NMS."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.approach import lift_dot
from model.gripper import Gripper
from model.sampling import (
    RegionOfInterest,
    SamplerConfig,
    detect_edges,
    friction_cone_angles,
    march_to_first_edge,
    sample_candidates,
    suppress_duplicates,
)
from store.camera import TelecentricCamera
from store.errors import ConfigError
from tests.model.synthetic import boxes_scene, camera, scene_from_depth

GRIPPER = Gripper("test", 0.008, 0.060, 0.012, 0.03, 0.008, 0.09, 0.5, 0.1)
CONFIG = SamplerConfig()
PLANE = 0.6
BOX = (200, 150, 230, 300, 0.03)  # 30 px (about 27 mm at 0.57 m) across, 150 px (135 mm) along v


def _on_valid(scene, uv):
    u = np.rint(uv[..., 0]).astype(int)
    v = np.rint(uv[..., 1]).astype(int)
    return scene.valid[v, u]


def test_a_box_on_a_plane_is_grasped_across_its_width():
    scene = boxes_scene([BOX])
    c = sample_candidates(scene, GRIPPER, CONFIG)
    assert len(c) >= 5
    u0, v0, u1, v1, h = BOX
    assert np.all((c.center_uv[:, 0] > u0) & (c.center_uv[:, 0] < u1 - 1))
    assert np.all((c.center_uv[:, 1] > v0) & (c.center_uv[:, 1] < v1 - 1))
    # closing along u, across the width: mostly straight, never beyond the friction cone (near corners)
    assert np.all(np.abs(c.angle_rad) <= math.atan(GRIPPER.mu) + 0.02)
    straight = np.abs(c.angle_rad) < 0.01
    assert straight.mean() > 0.7
    width = (u1 - 1 - u0) * (PLANE - h) / scene.camera.fx
    assert np.allclose(c.width_m[straight], width, atol=0.002)
    assert np.allclose(c.center_m[:, 2], PLANE - h, atol=1e-6)
    # the contacts are on the box's own pixels (the near side of the step), its first and last columns
    assert set(np.unique(c.contacts_uv[straight][:, :, 0])) <= {float(u0), float(u1 - 1)}
    spread = np.ptp(c.center_uv[:, 1])
    assert spread > 0.7 * (v1 - v0)  # along the whole box, not in one place


def test_a_pair_along_the_view_fails_the_friction_cone_as_it_is_wide_enough_in_3d():
    # 1.4 px apart in the image, 40 mm apart in depth (stereo noise): the width test (3D) passes it,
    # so the cone test must see the same 3D stroke, which runs along the view, far outside the cones
    cam = camera()
    uv = np.array([[[300.0, 200.0], [301.4, 200.0]]])
    m = cam.lift(uv, np.array([[0.60, 0.64]]))
    normals = np.array([[[-1.0, 0.0], [1.0, 0.0]]])
    assert np.linalg.norm(m[0, 1] - m[0, 0]) > GRIPPER.opening_min_m
    assert np.allclose(friction_cone_angles(uv, normals), 0.0)  # the image-plane test alone accepts it
    angles = friction_cone_angles(uv, normals, m)
    assert np.all(angles > math.radians(80)) and np.all(angles > math.atan(GRIPPER.mu))
    level = cam.lift(uv, np.array([[0.60, 0.60]]))  # the same pair at one depth: the same angles as before
    assert np.allclose(friction_cone_angles(uv, normals, level), friction_cone_angles(uv, normals))


def test_no_candidate_spans_the_gap_between_two_adjacent_boxes():
    left, right = (200, 150, 225, 300, 0.03), (235, 150, 260, 300, 0.03)  # a 10 px gap at u 225..234
    scene = boxes_scene([left, right])
    c = sample_candidates(scene, GRIPPER, CONFIG)
    assert len(c) >= 10
    in_gap = (c.center_uv[:, 0] >= 224) & (c.center_uv[:, 0] <= 235)
    assert not in_gap.any()
    on_left = c.contacts_uv[:, :, 0] < 230
    assert np.all(on_left[:, 0] == on_left[:, 1])  # both contacts on the same box
    assert np.any(c.center_uv[:, 0] < 225) and np.any(c.center_uv[:, 0] > 235)


def test_pairs_across_a_gap_fail_the_friction_cone_and_pairs_across_a_box_pass():
    # c1 on the left box's right face (outward +u), c2 on the right box's left face (outward -u)
    gap = friction_cone_angles(np.array([[[224.0, 200.0], [235.0, 200.0]]]), np.array([[[1.0, 0.0], [-1.0, 0.0]]]))
    across = friction_cone_angles(np.array([[[200.0, 200.0], [224.0, 200.0]]]), np.array([[[-1.0, 0.0], [1.0, 0.0]]]))
    assert np.allclose(gap, np.pi) and np.allclose(across, 0.0)
    tilted = friction_cone_angles(
        np.array([[[0.0, 0.0], [10.0, 0.0]]]), np.array([[[-1.0, 0.0], [np.cos(0.6), np.sin(0.6)]]])
    )
    assert tilted[0, 1] == pytest.approx(0.6) and tilted[0, 1] > math.atan(GRIPPER.mu)


def test_no_contact_or_centre_lies_on_a_hole():
    holes = [(205, 180, 228, 200), (195, 240, 215, 250), (100, 100, 400, 120), (212, 260, 218, 290)]
    scene = boxes_scene([BOX, (300, 150, 330, 300, 0.03)], holes=holes)
    c = sample_candidates(scene, GRIPPER, CONFIG)
    assert len(c) >= 5
    assert _on_valid(scene, c.contacts_uv).all()
    assert _on_valid(scene, c.center_uv).all()


def test_an_object_without_depth_and_holes_in_a_plane_give_no_candidates():
    scene = boxes_scene([], holes=[(200, 150, 230, 300), (300, 300, 320, 310), (50, 50, 60, 400)])
    assert len(sample_candidates(scene, GRIPPER, CONFIG)) == 0


def test_normals_point_out_of_the_box():
    scene = boxes_scene([BOX])
    uv, normals = detect_edges(scene, CONFIG).edge_pixels()
    assert len(uv) > 100
    u0, v0, u1, v1, _ = BOX
    centre = np.array([(u0 + u1 - 1) / 2, (v0 + v1 - 1) / 2])
    outward = np.sum(normals * (uv - centre), axis=1)
    assert np.all(outward > 0)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("depth", [0.4, 0.9])
def test_width_limits_are_in_metres(depth):
    cam = camera()
    width_m = 0.03
    px = round(width_m * cam.fx / (depth - 0.02))
    scene = boxes_scene([(300, 100, 300 + px, 300, 0.02)], plane_z=depth, cam=cam)
    wide = replace(GRIPPER, opening_max_m=0.035)
    narrow = replace(GRIPPER, opening_max_m=0.025)
    found = sample_candidates(scene, wide, CONFIG)
    pixel_m = (depth - 0.02) / cam.fx  # contacts sit on the first and last pixel centres: one pixel short
    assert len(found) > 0 and np.all(np.abs(found.width_m - (width_m - pixel_m)) < 0.1 * pixel_m + 2e-3)
    assert len(sample_candidates(scene, narrow, CONFIG)) == 0
    assert len(sample_candidates(scene, replace(GRIPPER, opening_min_m=0.034, opening_max_m=0.05), CONFIG)) == 0


def test_a_polygon_roi_keeps_contacts_inside():
    scene = boxes_scene([BOX, (350, 150, 380, 300, 0.03)])
    roi = RegionOfInterest(polygons_uv=(((340.5, 100.0), (400.0, 100.0), (400.0, 400.0), (340.5, 400.0)),))
    c = sample_candidates(scene, GRIPPER, CONFIG, roi)
    assert len(c) > 0
    assert np.all(c.contacts_uv[:, :, 0] >= 341)
    assert c.sampler["roi"]["polygons_uv"] is not None
    everywhere = sample_candidates(scene, GRIPPER, CONFIG)
    assert np.any(everywhere.contacts_uv[:, :, 0] < 300)


def test_a_box_roi_in_the_camera_frame_keeps_contacts_inside():
    scene = boxes_scene([BOX, (350, 150, 380, 300, 0.03)])
    x_split = scene.camera.lift(np.array([300.0, 0.0]), 0.57)[0]
    roi = RegionOfInterest(box_min_m=(x_split, -1.0, 0.5), box_max_m=(1.0, 1.0, 0.59))
    c = sample_candidates(scene, GRIPPER, CONFIG, roi)
    assert len(c) > 0
    assert np.all(c.contacts_m[:, :, 0] >= x_split) and np.all(c.contacts_m[:, :, 2] <= 0.59)


def test_sampling_is_deterministic_for_a_seed_and_ids_are_stable():
    scene = boxes_scene([BOX, (300, 120, 330, 330, 0.04), (400, 200, 460, 230, 0.02)], holes=[(310, 200, 320, 210)])
    config = replace(CONFIG, max_seeds=300, seed=7)
    a = sample_candidates(scene, GRIPPER, config)
    b = sample_candidates(scene, GRIPPER, config)
    assert len(a) > 0
    for name, value in a.arrays().items():
        assert np.array_equal(value, getattr(b, name)), name
    assert len(np.unique(a.ids)) == len(a)
    assert a.sampler["config"]["seed"] == 7


def test_candidates_are_ordered_and_limited():
    scene = boxes_scene([BOX, (300, 120, 330, 330, 0.04)])
    c = sample_candidates(scene, GRIPPER, replace(CONFIG, max_candidates=5))
    assert len(c) == 5
    assert np.all(np.diff(c.quality) <= 0)
    assert np.all((c.angle_rad >= -np.pi / 2) & (c.angle_rad < np.pi / 2))
    d = c.contacts_uv[:, 1] - c.contacts_uv[:, 0]
    assert np.allclose(np.arctan2(d[:, 1], d[:, 0]), c.angle_rad, atol=1e-5)


def test_every_approach_vector_of_sampled_candidates_is_perpendicular_and_of_length_L():
    scene = boxes_scene([BOX, (300, 120, 330, 330, 0.04)])
    c = sample_candidates(scene, GRIPPER, CONFIG)
    rng = np.random.default_rng(0)
    dots = c.center_uv + rng.normal(0, 30, c.center_uv.shape)
    v = lift_dot(dots, c.center_m, c.closing_m, scene.camera, GRIPPER.approach_length_m)
    assert np.allclose(np.linalg.norm(v, axis=1), GRIPPER.approach_length_m)
    assert np.max(np.abs(np.sum(v * c.closing_m, axis=1))) < 1e-9


def test_marching_catches_a_thin_diagonal_edge():
    edges = np.zeros((100, 100), bool)
    k = np.arange(10, 90)
    edges[k, k] = True  # an 8-connected diagonal line
    starts = np.stack([k - 5, k + 5], axis=1)[5:-5]  # below the diagonal, 5 px away along -u
    direction = np.tile([[np.sqrt(0.5), -np.sqrt(0.5)]], (len(starts), 1)).astype(np.float32)
    hit = march_to_first_edge(edges, starts, direction, np.full(len(starts), 20.0), 1)
    assert np.all(hit[:, 0] >= 0)
    assert np.all(edges[hit[:, 1], hit[:, 0]])
    short = march_to_first_edge(edges, starts, direction, np.full(len(starts), 3.0), 1)
    assert np.all(short == -1)  # the line is about 7 steps away


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 200))
def test_suppression_leaves_no_two_near_duplicates(seed, n):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 60, (n, 2))
    angles = rng.uniform(-np.pi / 2, np.pi / 2, n)
    score = rng.random(n)
    keep = suppress_duplicates(centres, angles, score, 6.0, 0.3)
    assert len(keep) >= 1 and np.all(np.diff(keep) > 0)
    c, a = centres[keep], angles[keep]
    dist = np.linalg.norm(c[:, None] - c[None], axis=2)
    dang = np.abs((a[:, None] - a[None] + np.pi / 2) % np.pi - np.pi / 2)
    close = (dist < 6.0) & (dang < 0.3)
    np.fill_diagonal(close, False)
    assert not close.any()
    assert np.argmax(score) in keep  # the best one always survives


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("edge_low_m", -1.0),
        ("edge_high_m", 0.0),
        ("holes", "fill"),
        ("max_seeds", 0),
        ("max_candidates", 1.5),
        ("nms_angle_rad", 3.0),
        ("depth_max_m", -0.5),
        ("min_height_m", -0.1),
        ("seed", -1),
    ],
)
def test_config_errors_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        SamplerConfig(**{field: value})


def test_config_round_trips_and_roi_errors():
    assert SamplerConfig.from_dict(CONFIG.to_dict()) == CONFIG
    with pytest.raises(ConfigError, match="unknown"):
        SamplerConfig.from_dict({"edge_lo": 1})
    with pytest.raises(ConfigError, match="polygon 0"):
        RegionOfInterest(polygons_uv=(((0.0, 0.0), (1.0, 1.0)),))
    with pytest.raises(ConfigError, match="box_min_m"):
        RegionOfInterest(box_min_m=(0.0, 0.0, 1.0), box_max_m=(1.0, 1.0, 0.5))
    with pytest.raises(ConfigError, match="polygon or a box"):
        RegionOfInterest()


def test_a_telecentric_scene_is_sampled_in_metres():
    cam = TelecentricCamera(640, 480, 0.0005, 320.0, 240.0)
    scene = boxes_scene([(200, 150, 250, 300, 0.03)], cam=cam)  # 50 px = 25 mm across
    c = sample_candidates(scene, GRIPPER, CONFIG)
    straight = np.abs(c.angle_rad) < 0.01
    assert straight.sum() >= 5
    assert np.allclose(c.width_m[straight], 49 * 0.0005, atol=1e-6)
    assert np.allclose(c.finger_px, GRIPPER.finger_width_m / 0.0005)


def test_with_holes_ignored_only_measured_steps_are_edges():
    # the box's right side borders a shadow: with holes="far" that border is an edge, with "ignore" it is not
    scene = boxes_scene([BOX], holes=[(230, 100, 290, 350)])
    far = detect_edges(scene, CONFIG).edges
    ignore = detect_edges(scene, replace(CONFIG, holes="ignore")).edges
    assert far[160:290, 227:231].any() and not ignore[160:290, 227:233].any()
    assert ignore[160:290, 198:202].any()  # the measured step on the left
    assert len(sample_candidates(scene, GRIPPER, CONFIG)) > 0
    assert len(sample_candidates(scene, GRIPPER, replace(CONFIG, holes="ignore"))) == 0


def test_empty_and_flat_scenes_give_no_candidates():
    cam = camera()
    for depth in (np.zeros((cam.height, cam.width)), np.full((cam.height, cam.width), 0.5)):
        assert len(sample_candidates(scene_from_depth(depth, cam), GRIPPER, CONFIG)) == 0


@settings(max_examples=15, deadline=None)
@given(
    u0=st.integers(60, 400),
    v0=st.integers(40, 200),
    width_m=st.floats(0.012, 0.05),
    height_m=st.floats(0.01, 0.05),
    plane_z=st.floats(0.45, 0.9),
    gap_px=st.integers(3, 15),
)
def test_property_boxes_are_grasped_across_and_never_across_a_gap(u0, v0, width_m, height_m, plane_z, gap_px):
    cam = camera()
    z = plane_z - height_m
    px = round(width_m * cam.fx / z)
    v1 = v0 + 3 * px + 60  # long along v: only the width fits the gripper
    boxes = [(u0, v0, u0 + px, v1, height_m), (u0 + px + gap_px, v0, u0 + 2 * px + gap_px, v1, height_m)]
    scene = boxes_scene(boxes, plane_z=plane_z, cam=cam)
    c = sample_candidates(scene, GRIPPER, CONFIG)
    in_box = [(c.center_uv[:, 0] > b[0]) & (c.center_uv[:, 0] < b[2] - 1) for b in boxes]
    assert np.all(in_box[0] | in_box[1])  # every centre on a box, none in the gap
    straight = np.abs(c.angle_rad) < 0.01
    assert np.allclose(c.width_m[straight], (px - 1) * z / cam.fx, atol=1e-4)
    if gap_px >= 6:  # narrower gaps blur into one edge between the boxes: then neither may be found
        assert straight.sum() >= 4 and in_box[0].any() and in_box[1].any()
