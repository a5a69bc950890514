"""The observed-depth collision check: what a gripper on its way in would hit, seen by the camera."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.approach import gripper_poses
from model.collision import (
    CollisionCheckConfig,
    blocked_only_on_first,
    free_first,
    in_swept_volume,
    observed_hits,
    turn_until_free,
    turned_approaches,
)
from model.gripper import Gripper
from model.grippers import default_gripper_file
from store.errors import ConfigError
from tests.model.synthetic import camera, scene_from_depth

GRIPPER = Gripper.load(default_gripper_file())
CHECK = CollisionCheckConfig()
CAM = camera(640, 480, f=1200.0)  # 0.83 mm per pixel at 1 m
FLOOR_M = 1.0
CENTRE = np.array([[0.0, 0.0, 0.98]])  # a grasp 20 mm above the floor
CLOSING = np.array([[1.0, 0.0, 0.0]])
DOWN = np.array([[0.0, 0.0, -GRIPPER.approach_length_m]])  # v points back up the camera axis
WIDTH = np.array([0.02])


def depth_with_pillar(x_m: float, top_m: float, half_y_m: float = 0.004) -> np.ndarray:
    """The floor at 1 m with a pillar 6 mm along x and ``2 half_y_m`` along y whose top, at depth
    ``top_m``, is centred at x = ``x_m``, y = 0."""
    depth = np.full((CAM.height, CAM.width), FLOOR_M)
    u0, u1 = (CAM.fx * np.array([x_m - 0.003, x_m + 0.003]) / top_m + CAM.cx).astype(int)
    v0, v1 = (CAM.fy * np.array([-half_y_m, half_y_m]) / top_m + CAM.cy).astype(int)
    depth[v0 : v1 + 1, u0 : u1 + 1] = top_m
    return depth


def hits_over(depth: np.ndarray, T: np.ndarray, width: np.ndarray = WIDTH) -> np.ndarray:
    scene = scene_from_depth(depth, CAM)
    return observed_hits(scene.point_map(), CAM, T, width, GRIPPER, CHECK)


@pytest.mark.parametrize(
    ("where", "x_m", "top_m", "hit"),
    [
        ("where the right finger comes down", 0.019, 0.95, True),
        ("under the palm, beside the fingers", 0.035, 0.95, True),
        ("beside the fingers, below the palm", 0.035, 0.97, False),
        ("far from the gripper", 0.12, 0.95, False),
        ("between the jaws (the part grasped)", 0.0, 0.975, False),
    ],
)
def test_a_pillar_is_a_hit_only_inside_the_swept_gripper(where, x_m, top_m, hit):
    T = gripper_poses(CENTRE, CLOSING, DOWN)
    hits = hits_over(depth_with_pillar(x_m, top_m), T)
    assert (hits[0] > CHECK.max_hits) == hit, where


def test_the_tip_clearance_asks_for_free_space_under_the_fingertips_only():
    T = gripper_poses(CENTRE, CLOSING, DOWN)
    scene = scene_from_depth(depth_with_pillar(0.019, 0.995), CAM)  # 2 mm below the right tip and its margin
    under_part = scene_from_depth(depth_with_pillar(0.0, 0.995), CAM)  # the same under the part grasped
    exact = CollisionCheckConfig(tip_clearance_m=0.0)
    wary = CollisionCheckConfig(tip_clearance_m=0.004)
    assert observed_hits(scene.point_map(), CAM, T, WIDTH, GRIPPER, exact)[0] == 0
    assert observed_hits(scene.point_map(), CAM, T, WIDTH, GRIPPER, wary)[0] > 0
    assert observed_hits(under_part.point_map(), CAM, T, WIDTH, GRIPPER, wary)[0] == 0


def test_the_bare_floor_below_the_fingertips_is_free():
    T = gripper_poses(CENTRE, CLOSING, DOWN)
    assert hits_over(np.full((CAM.height, CAM.width), FLOOR_M), T)[0] == 0


def test_a_tilted_approach_passes_a_pillar_the_straight_one_hits():
    depth = depth_with_pillar(0.035, 0.95)  # under the palm of the straight-down approach
    tilt = np.radians(40.0)
    away = np.array([[0.0, np.sin(tilt), -np.cos(tilt)]]) * GRIPPER.approach_length_m  # tilted about the stroke
    T = gripper_poses(np.repeat(CENTRE, 2, 0), np.repeat(CLOSING, 2, 0), np.concatenate([DOWN, away]))
    straight, tilted = hits_over(depth, T, np.repeat(WIDTH, 2))
    assert straight > CHECK.max_hits and tilted == 0


def random_heap(rng: np.random.Generator) -> np.ndarray:
    """The floor at 1 m with 30 random boxes standing 5-60 mm high."""
    depth = np.full((CAM.height, CAM.width), FLOOR_M)
    for _ in range(30):
        u, v = rng.integers(0, CAM.width - 40), rng.integers(0, CAM.height - 40)
        w, h = rng.integers(10, 40, size=2)
        depth[v : v + h, u : u + w] = np.minimum(depth[v : v + h, u : u + w], FLOOR_M - rng.uniform(0.005, 0.06))
    return depth


def random_poses(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    centre = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.08, 0.08, n), rng.uniform(0.95, 0.99, n)])
    angle = rng.uniform(0, np.pi, n)
    closing = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(n)])
    v = np.column_stack([rng.normal(0, 0.3, n), rng.normal(0, 0.3, n), -np.ones(n)])
    v = v - np.sum(v * closing, axis=1, keepdims=True) * closing
    v = GRIPPER.approach_length_m * v / np.linalg.norm(v, axis=1, keepdims=True)
    return gripper_poses(centre, closing, v), rng.uniform(0.01, 0.05, n)


def test_all_candidates_at_once_equal_one_at_a_time():
    rng = np.random.default_rng(3)
    depth = random_heap(rng)
    T, width = random_poses(rng, 24)
    together = hits_over(depth, T, width)
    alone = [hits_over(depth, T[i : i + 1], width[i : i + 1])[0] for i in range(len(T))]
    assert together.tolist() == alone
    assert (together > 0).any() and (together == 0).any()  # the heap makes both kinds


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_turning_the_gripper_half_way_about_its_approach_changes_nothing(seed):
    rng = np.random.default_rng(seed)
    depth = random_heap(rng)
    T, width = random_poses(rng, 6)
    turned = T.copy()
    turned[:, :3, 0:2] *= -1  # 180 degrees about z: the volume is symmetric in x and y
    assert hits_over(depth, T, width).tolist() == hits_over(depth, turned, width).tolist()


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_the_lattice_inside_the_volume_is_inside_and_the_band_outside_is_not(seed):
    exact = CollisionCheckConfig(margin_m=0.0, tip_clearance_m=0.0)
    rng = np.random.default_rng(seed)
    width = rng.uniform(0.008, 0.06)
    inner = min(width / 2 + exact.clearance_m, GRIPPER.opening_max_m / 2)
    base = exact.insertion_m - GRIPPER.finger_depth_m
    finger = np.column_stack([
        rng.uniform(inner, inner + GRIPPER.finger_thickness_m, 100) * rng.choice([-1, 1], 100),
        rng.uniform(-GRIPPER.finger_width_m / 2, GRIPPER.finger_width_m / 2, 100),
        rng.uniform(base - GRIPPER.approach_length_m, exact.insertion_m, 100),
    ])  # fmt: skip
    between = np.column_stack([
        rng.uniform(-inner * 0.99, inner * 0.99, 100), rng.uniform(-0.006, 0.006, 100), rng.uniform(base * 0.99, 0.01, 100)
    ])  # fmt: skip
    beyond_tips = finger + np.array([0.0, 0.0, exact.insertion_m + 0.001 - finger[:, 2].min()])
    inside = in_swept_volume(np.stack([finger, between, beyond_tips]), np.full(3, width), GRIPPER, exact)
    assert inside[0].all() and not inside[1].any() and not inside[2].any()
    just_past = finger * np.array([1.0, 1.0, 0.0]) + np.array([0.0, 0.0, exact.insertion_m + 0.001])
    padded = in_swept_volume(
        just_past[None], np.full(1, width), GRIPPER, CollisionCheckConfig(margin_m=0.0015, tip_clearance_m=0.0)
    )
    tipped = in_swept_volume(
        just_past[None], np.full(1, width), GRIPPER, CollisionCheckConfig(margin_m=0.0, tip_clearance_m=0.0015)
    )
    assert tipped.all()
    assert padded.all() and not in_swept_volume(just_past[None], np.full(1, width), GRIPPER, exact).any()


def test_only_the_candidates_blocked_on_the_first_approach_and_free_on_the_other_are_marked():
    hits = np.array([0, 3, 3, 1, 0])
    other = np.array([5, 0, 4, 0, 0])
    strict = blocked_only_on_first(hits, other, CollisionCheckConfig(max_hits=0))
    tolerant = blocked_only_on_first(hits, other, CollisionCheckConfig(max_hits=1))
    assert strict.tolist() == [False, True, False, True, False]
    assert tolerant.tolist() == [False, True, False, False, False]  # one hit is tolerated: not blocked


def test_free_first_keeps_each_groups_order():
    order = np.array([4, 2, 0, 3, 1])
    hits = np.array([0, 9, 5, 0, 1])  # max_hits 2: 0, 3, 4 free
    tolerant = CollisionCheckConfig(max_hits=2)
    assert free_first(order, hits, tolerant).tolist() == [4, 0, 3, 2, 1]
    assert free_first(order, np.full(5, 9), tolerant).tolist() == order.tolist()  # none free: the ranking stays


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("clearance_m", -0.001),
        ("insertion_m", float("nan")),
        ("margin_m", -0.001),
        ("tip_clearance_m", -0.001),
        ("max_hits", -1),
        ("grid_px", 1),
    ],
)
def test_a_bad_setting_is_refused_by_name(field, value):
    with pytest.raises(ConfigError, match=field):
        CollisionCheckConfig(**{field: value})


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_turning_keeps_length_and_stroke_and_turns_by_the_angle_asked(seed):
    rng = np.random.default_rng(seed)
    closing = rng.normal(size=(5, 3))
    closing /= np.linalg.norm(closing, axis=1, keepdims=True)
    v = np.cross(closing, rng.normal(size=(5, 3)))  # perpendicular to the stroke
    angles = rng.uniform(-np.pi, np.pi, 4)
    fan = turned_approaches(v, closing, angles)
    assert np.allclose(np.linalg.norm(fan, axis=-1), np.linalg.norm(v, axis=1)[:, None])
    assert np.allclose(np.sum(fan * closing[:, None], axis=-1), 0, atol=1e-9)
    cos = np.sum(fan * v[:, None], axis=-1) / np.sum(v * v, axis=1)[:, None]
    assert np.allclose(cos, np.cos(angles)[None], atol=1e-9)


def test_a_blocked_approach_is_turned_the_least_that_frees_it():
    depth = depth_with_pillar(0.0, 0.90, half_y_m=0.012)  # a wall 8 cm above the grasp, across its stroke
    free_v, free_hits = turn_until_free(
        scene_from_depth(depth, CAM).point_map(), CAM, CENTRE, CLOSING, DOWN, WIDTH, GRIPPER, CHECK
    )
    blocked = hits_over(depth, gripper_poses(CENTRE, CLOSING, DOWN))[0]
    tilt = np.degrees(np.arccos(-free_v[0, 2] / np.linalg.norm(free_v[0])))
    assert blocked > CHECK.max_hits and free_hits[0] <= CHECK.max_hits
    assert abs(free_v[0] @ CLOSING[0]) < 1e-9 and 2 * CHECK.turn_step_deg - 1e-6 <= tilt <= CHECK.max_tilt_deg
    for smaller in np.arange(CHECK.turn_step_deg, tilt - 1e-6, CHECK.turn_step_deg):  # every smaller turn is blocked
        for sign in (1, -1):
            v = turned_approaches(DOWN, CLOSING, np.radians([sign * smaller]))[:, 0]
            assert hits_over(depth, gripper_poses(CENTRE, CLOSING, v))[0] > CHECK.max_hits


def test_a_free_approach_is_kept_and_with_nothing_free_the_fewest_hits_win():
    floor = scene_from_depth(np.full((CAM.height, CAM.width), FLOOR_M), CAM).point_map()
    v, hits = turn_until_free(floor, CAM, CENTRE, CLOSING, DOWN, WIDTH, GRIPPER, CHECK)
    assert np.allclose(v, DOWN) and hits[0] == 0
    wall = scene_from_depth(np.full((CAM.height, CAM.width), 0.97), CAM).point_map()  # everything is in the way
    never = CollisionCheckConfig(max_turn_deg=30.0)
    v, hits = turn_until_free(wall, CAM, CENTRE, CLOSING, DOWN, WIDTH, GRIPPER, never)
    fan = turned_approaches(DOWN, CLOSING, np.radians([0, 10, -10, 20, -20, 30, -30]))[0]
    every = hits_over(np.full((CAM.height, CAM.width), 0.97), gripper_poses(np.repeat(CENTRE, 7, 0),
                      np.repeat(CLOSING, 7, 0), fan), np.repeat(WIDTH, 7))  # fmt: skip
    assert hits[0] == every.min() > never.max_hits


def test_a_box_sampled_more_finely_than_its_pixels_counts_each_pixel_once():
    depth = depth_with_pillar(0.019, 0.95)  # where the right finger comes down
    pillar_px = int((depth < FLOOR_M).sum())
    fine = CollisionCheckConfig(grid_px=512)  # the box is ~110 x 25 px: rows and columns repeat
    T = gripper_poses(CENTRE, CLOSING, DOWN)
    hits = observed_hits(scene_from_depth(depth, CAM).point_map(), CAM, T, WIDTH, GRIPPER, fine)[0]
    assert CHECK.max_hits < hits <= pillar_px
