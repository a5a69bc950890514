"""Real-depth guards: the support plane and working volume, dropped candidates, the approach tilt limit."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.approach import clamp_tilt
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.guards import (
    GuardConfig,
    filter_candidates,
    fit_support_plane,
    guarded_sample,
    in_working_volume,
    working_volume,
)
from model.sampling import SamplerConfig, sample_candidates
from store.candidates import Candidates, candidate_ids
from store.errors import ConfigError
from tests.model.synthetic import boxes_scene, camera

GRIPPER = Gripper("test", 0.008, 0.060, 0.012, 0.03, 0.008, 0.09, 0.5, 0.1)
FLOOR = 0.6
PART = (100, 300, 130, 420, 0.03)  # a 30 mm high part on the floor
PLATE = (250, 100, 600, 400, 0.10)  # a plate 100 mm above the floor, larger than the floor left visible
SPECK = (60, 60, 75, 120, 0.30)  # a stereo speck 0.3 m in front of the floor
RIM = (450, 420, 480, 470, 0.10)  # a bin's rim, as high as the plate and narrow enough to grasp


def _outlier_scene():
    return boxes_scene([PART, PLATE, SPECK, RIM], plane_z=FLOOR)


def _inside(uv: np.ndarray, box: tuple) -> np.ndarray:
    u0, v0, u1, v1, _ = box
    return (uv[..., 0] >= u0 - 1) & (uv[..., 0] <= u1) & (uv[..., 1] >= v0 - 1) & (uv[..., 1] <= v1)


def test_the_support_plane_is_the_floor_not_the_plate_that_holds_more_points():
    scene = _outlier_scene()
    plate_share = (PLATE[2] - PLATE[0]) * (PLATE[3] - PLATE[1]) / (scene.width * scene.height)
    assert plate_share > 0.3  # the plate is the largest plane in view
    plane = fit_support_plane(scene.point_map()[scene.valid], GuardConfig())
    assert plane is not None
    assert plane.depth_m[0] == pytest.approx(FLOOR, abs=1e-4) and plane.depth_m[1] == pytest.approx(FLOOR, abs=1e-4)
    assert plane.normal[2] == pytest.approx(-1.0, abs=1e-6)
    assert plane.behind == 0.0


def test_far_outliers_metres_behind_are_not_the_support():
    scene = _outlier_scene()
    depth = scene.depth.copy()
    rng = np.random.default_rng(3)
    far = rng.random(depth.shape) < 0.03  # 3 % of the pixels scattered 2.5-4 m away
    depth[far] = rng.uniform(2.5, 4.0, far.sum())
    scene = replace(scene, depth=depth)
    working, report = working_volume(scene, GuardConfig(), GRIPPER.opening_max_m)
    assert report.support is not None and report.support.depth_m[1] == pytest.approx(FLOOR, abs=1e-4)
    assert working is not None and not working[far].any()
    assert report.depth_range_m is not None and report.depth_range_m[1] < FLOOR + 0.02


def test_the_working_volume_is_the_gripper_opening_above_the_floor_unless_given():
    scene = _outlier_scene()
    working, report = working_volume(scene, GuardConfig(), GRIPPER.opening_max_m)
    assert working is not None and report.range_source == "estimated"
    assert report.height_range_m == (-0.015, GRIPPER.opening_max_m)
    assert report.depth_range_m == pytest.approx((FLOOR - PART[4], FLOOR), abs=1e-6)
    u0, v0, u1, v1, _ = PART
    assert working[v0:v1, u0:u1].all()  # the part
    assert not working[PLATE[1] : PLATE[3], PLATE[0] : PLATE[2]].any()  # the plate 0.1 m above
    assert not working[SPECK[1] : SPECK[3], SPECK[0] : SPECK[2]].any()
    _, taller = working_volume(scene, GuardConfig(max_height_m=0.2), GRIPPER.opening_max_m)
    assert taller.depth_range_m == pytest.approx((FLOOR - PLATE[4], FLOOR), abs=1e-6)
    none, given = working_volume(scene, GuardConfig(), GRIPPER.opening_max_m, 0.2, 0.7)
    assert none is None and given.range_source == "given" and given.depth_range_m == (0.2, 0.7)


def test_guards_drop_planted_outliers_that_the_bare_sampler_grasps():
    scene = _outlier_scene()
    bare = sample_candidates(scene, GRIPPER, SamplerConfig())
    on_rim = _inside(bare.center_uv, RIM)
    on_speck = _inside(bare.center_uv, SPECK)
    assert on_rim.any() and on_speck.any()  # without guards both are grasped
    guarded, _, report = guarded_sample(scene, GRIPPER, SamplerConfig(), GuardConfig())
    assert len(guarded) > 0
    for outlier in (PLATE, SPECK, RIM):
        assert not _inside(guarded.contacts_uv, outlier).any()
    assert _inside(guarded.center_uv, PART).all()
    assert in_working_volume(report, guarded.contacts_m.reshape(-1, 3).astype(np.float64)).all()
    assert guarded.sampler["guards"]["config"] == GuardConfig().to_dict()
    off, _, off_report = guarded_sample(scene, GRIPPER, SamplerConfig(), GuardConfig(enabled=False))
    assert np.array_equal(off.ids, bare.ids) and off_report.depth_range_m is None


def _candidates(contacts_uv: np.ndarray, depth_m: np.ndarray) -> Candidates:
    """Candidates from (N, 2, 2) contact pixels and (N, 2) contact depths on the test camera."""
    cam = camera()
    uv = np.asarray(contacts_uv, np.float64)
    m = cam.lift(uv, np.asarray(depth_m, np.float64))
    d = uv[:, 1] - uv[:, 0]
    n = len(uv)
    return Candidates(
        ids=candidate_ids("guards", uv),
        contacts_uv=uv.astype(np.float32),
        contacts_m=m.astype(np.float32),
        center_uv=cam.project(m.mean(axis=1)).astype(np.float32),
        center_m=m.mean(axis=1).astype(np.float32),
        angle_rad=np.arctan2(d[:, 1], d[:, 0]).astype(np.float32),
        width_m=np.linalg.norm(m[:, 1] - m[:, 0], axis=1).astype(np.float32),
        width_px=np.linalg.norm(d, axis=1).astype(np.float32),
        finger_px=np.full(n, 10.0, np.float32),
        quality=np.ones(n, np.float32),
        scene_id="guards",
        sampler={},
    )


def test_narrow_pairs_strokes_along_the_view_and_grasps_on_the_floor_are_dropped_and_counted():
    # on a floor at 0.6 m, 30 mm above it: 0: a 1.4 px pair 40 mm apart in depth (depth noise);
    # 1: 20 px with 60 mm in depth (stroke ~70 deg out of the image plane); 2: a fine 20 px grasp, level;
    # 3: 20 px, stroke 30 deg out of the plane; 4: a fine grasp, but on the floor itself (a seam)
    uv = np.array(
        [[[100, 100], [101, 101]], [[200, 200], [220, 200]], [[300, 300], [320, 300]], [[50, 50], [70, 50]],
         [[400, 300], [420, 300]]]
    )  # fmt: skip
    z = 0.57
    w = 20 * z / 600  # metres across 20 px
    depth = np.array(
        [[z - 0.02, z + 0.02], [z - 0.03, z + 0.03], [z, z], [z, z + w * math.tan(math.radians(30))], [0.6, 0.6]]
    )
    candidates = _candidates(uv, depth)
    _, report = working_volume(boxes_scene([]), GuardConfig(), GRIPPER.opening_max_m)
    kept = filter_candidates(candidates, GuardConfig(), report)
    assert report.dropped == {"on_support": 1, "narrow": 1, "stroke_tilt": 1} and report.candidates_in == 5
    assert kept.ids.tolist() == candidates.ids[[2, 3]].tolist()
    stricter = filter_candidates(candidates, GuardConfig(max_stroke_tilt_deg=20), report)
    assert kept.ids[:1].tolist() == stricter.ids.tolist() and report.dropped["stroke_tilt"] == 2
    lower = filter_candidates(candidates, GuardConfig(min_center_height_m=0.035), report)
    assert len(lower) == 0 and report.dropped["on_support"] == 5  # 30 mm is now too low as well


def _perpendicular(closing: np.ndarray, angle: float) -> np.ndarray:
    a0 = np.array([0.0, 0.0, 1.0]) - closing[2] * closing
    a0 /= np.linalg.norm(a0)
    b = np.cross(closing, a0)
    return np.cos(angle) * a0 + np.sin(angle) * b


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(-0.6, 0.6),
    st.floats(-np.pi, np.pi),
    st.floats(5.0, 80.0),
)
def test_the_tilt_limit_turns_an_approach_back_never_from_behind(psi, lift, angle, limit_deg):
    closing = np.array([np.cos(psi) * np.cos(lift), np.sin(psi) * np.cos(lift), np.sin(lift)])
    approach = _perpendicular(closing, angle)  # any direction on the plane perpendicular to the stroke
    v = -0.1 * approach[None]
    out, changed = clamp_tilt(v, closing[None], math.radians(limit_deg))
    a = -out[0] / np.linalg.norm(out[0])
    tilt = math.degrees(math.acos(np.clip(a[2], -1, 1)))
    least = math.degrees(math.asin(abs(closing[2])))  # the least tilt on that plane
    assert np.linalg.norm(out[0]) == pytest.approx(0.1)
    assert abs(out[0] @ closing) < 1e-9
    assert a[2] > 0  # moves away from the camera: never from behind the surface
    assert tilt <= max(limit_deg, least) + 1e-6
    was = math.degrees(math.acos(np.clip(approach[2], -1, 1)))
    assert bool(changed[0]) == (was > max(limit_deg, least) + 1e-6) or abs(was - max(limit_deg, least)) < 1e-5
    if not changed[0]:
        assert np.allclose(out, v)


def test_guard_config_names_the_bad_field():
    with pytest.raises(ConfigError, match="max_tilt_deg"):
        GuardConfig(max_tilt_deg=95)
    with pytest.raises(ConfigError, match="min_width_px"):
        GuardConfig(min_width_px=0)
    with pytest.raises(ConfigError, match="unknown"):
        GuardConfig.from_dict({"max_height": 1})
    assert GuardConfig.from_dict(GuardConfig().to_dict()) == GuardConfig()


def test_a_synthetic_heap_keeps_its_top_and_its_feasible_grasps_under_its_heap_height():
    from pathlib import Path

    from store.read import read_scene
    from store.synthetic import SYNTHETIC_HEAP_HEIGHT_M, heap_height_m

    samples = Path(__file__).resolve().parents[2] / "sample_scenes"
    scene = read_scene(samples / "tee-00000.tif")
    assert heap_height_m(scene.source.path) == SYNTHETIC_HEAP_HEIGHT_M  # it has a ground-truth sidecar
    gripper = Gripper.load(default_gripper_file())
    guards = GuardConfig().with_heap_height(SYNTHETIC_HEAP_HEIGHT_M)
    guarded, _, report = guarded_sample(scene, gripper, SamplerConfig(), guards)
    bare, _, _ = guarded_sample(scene, gripper, SamplerConfig(), GuardConfig(enabled=False))
    assert report.height_range_m[1] == SYNTHETIC_HEAP_HEIGHT_M
    assert guarded.sampler["guards"]["config"]["max_height_m"] == SYNTHETIC_HEAP_HEIGHT_M
    assert len(guarded) >= 0.9 * len(bare)
    # the model layer looks at no file: without the height given, the gripper's opening, sidecar or not
    shallow, _, shallow_report = guarded_sample(scene, gripper, SamplerConfig(), GuardConfig())
    assert shallow_report.height_range_m[1] == gripper.opening_max_m
    assert len(shallow) < 0.5 * len(bare)  # what the gripper's opening as the height cut away


def test_the_guards_use_the_heap_height_they_are_given_unless_max_height_is_set():
    default = GuardConfig()
    assert default.with_heap_height(None) is default  # a real scene: the gripper's opening
    assert default.with_heap_height(0.2) == GuardConfig(max_height_m=0.2)
    assert GuardConfig(max_height_m=0.05).with_heap_height(0.2).max_height_m == 0.05  # --guards.max-height-m wins
    with pytest.raises(ConfigError, match="max_height_m"):
        default.with_heap_height(-1.0)
    scene = _outlier_scene()
    _, given = working_volume(scene, default.with_heap_height(0.2), GRIPPER.opening_max_m)
    _, opening = working_volume(scene, default.with_heap_height(None), GRIPPER.opening_max_m)
    assert given.height_range_m == (-default.below_support_m, 0.2)
    assert opening.height_range_m == (-default.below_support_m, GRIPPER.opening_max_m)
