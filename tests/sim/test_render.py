"""Rendering: depth agrees with the meshes; stereo shadow, noise and holes behave like a stereo camera."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import trimesh

from sim.camera import ENSENSO_N35_150457
from sim.render import BIN_ID, SceneGeometry, render_ground_truth, simulate_stereo
from store.camera import PinholeCamera

N35 = ENSENSO_N35_150457


def _scaled(config, factor: int, **changes):
    c = config.left
    left = PinholeCamera(
        c.width // factor, c.height // factor, c.fx / factor, c.fy / factor, c.cx / factor, c.cy / factor
    )
    return dataclasses.replace(config, left=left, right_cx=config.right_cx / factor, **changes)


def _plane(z: float, size: float = 3.0) -> trimesh.Trimesh:
    return trimesh.creation.box(
        extents=(size, size, 0.01), transform=trimesh.transformations.translation_matrix((0, 0, z + 0.005))
    )


def test_valid_depth_lies_on_the_ground_truth_meshes(tee_scene):
    gt, scene = tee_scene.gt, tee_scene.scene
    geometry = SceneGeometry.from_poses(gt.mesh, gt.T_camera_object, gt.bin_mesh_camera())
    points = scene.points[scene.valid]
    sample = points[np.random.default_rng(0).choice(len(points), 20000, replace=False)]
    near, _, _ = geometry.closest(sample)
    distance = np.linalg.norm(near - sample, axis=1)
    sigma = gt.camera.depth_sigma_m(sample[:, 2])
    assert np.median(distance / sigma) < 1.0
    assert np.mean(distance <= 4 * sigma + 2e-4) > 0.995
    assert 0.5 < scene.valid.mean() < 0.95


def test_every_part_pixel_belongs_to_a_visible_part(tee_scene):
    geometry = SceneGeometry.from_poses(tee_scene.gt.mesh, tee_scene.gt.T_camera_object, tee_scene.gt.bin_mesh_camera())
    image = render_ground_truth(geometry, tee_scene.gt.camera.left)
    ids = np.unique(image.instance)
    assert BIN_ID in ids
    assert set(range(tee_scene.gt.count)) & set(ids.tolist()), "parts are in view"
    assert np.all(ids >= BIN_ID) and ids.max() < tee_scene.gt.count


def test_a_box_casts_a_stereo_shadow_on_the_side_away_from_the_second_camera():
    config = _scaled(N35, 2, hole_rate=0.0, disparity_noise_px=0.0)
    floor_z, height = 0.7, 0.06
    box = trimesh.creation.box(
        extents=(0.05, 0.05, height), transform=trimesh.transformations.translation_matrix((0, 0, floor_z - height / 2))
    )
    geometry = SceneGeometry([box], _plane(floor_z))
    gt = render_ground_truth(geometry, config.left)
    stereo = simulate_stereo(geometry, config, gt, np.random.default_rng(0))
    row = round(config.left.cy)
    on_box = np.flatnonzero(gt.instance[row] == 0)
    left_edge, right_edge = on_box.min(), on_box.max()
    # the right camera (baseline along +x) cannot see the floor just left of the box
    expected_m = (config.baseline_m + 0.025) * height / floor_z
    expected_px = expected_m / (floor_z / config.left.fx)
    shadow = np.flatnonzero(~stereo.valid[row, :left_edge])
    run = left_edge - shadow.min() if len(shadow) else 0
    assert run == pytest.approx(expected_px, abs=2.5)
    assert stereo.valid[row, right_edge + 2 : right_edge + 40].all(), "no shadow on the side facing the camera"
    assert stereo.reasons["stereo_shadow"] > 0


def test_depth_noise_grows_with_depth_squared():
    config = _scaled(N35, 4, hole_rate=0.0)
    spread = []
    for z in (0.5, 1.0):
        geometry = SceneGeometry([], _plane(z))
        gt = render_ground_truth(geometry, config.left)
        stereo = simulate_stereo(geometry, config, gt, np.random.default_rng(1))
        error = stereo.depth[stereo.valid] - z
        spread.append(error.std())
        assert abs(error.mean()) < 0.2 * error.std() + 1e-5
    assert spread[1] / spread[0] == pytest.approx(4.0, rel=0.15)
    assert spread[0] == pytest.approx(float(config.depth_sigma_m(0.5)), rel=0.2)


def test_small_holes_appear_at_the_configured_rate():
    config = _scaled(N35, 2, hole_rate=200.0, disparity_noise_px=0.0)
    geometry = SceneGeometry([], _plane(0.7))
    gt = render_ground_truth(geometry, config.left)
    stereo = simulate_stereo(geometry, config, gt, np.random.default_rng(2))
    # the left 60 % of the image: the right camera sees all of it at this distance
    columns = int(0.6 * config.left.width)
    holes = (~stereo.valid & np.isfinite(gt.depth))[:, :columns].astype(np.uint8)
    count, _, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=8)
    expected = 200.0 * columns * config.left.height / 1e6
    assert 0.6 * expected < count - 1 < 1.3 * expected
    r_max = config.hole_radius_px[1]
    assert stats[1:, cv2.CC_STAT_AREA].max() <= 3 * np.pi * (r_max + 1) ** 2, "small, round-ish holes (a few may touch)"
    assert np.isnan(stereo.points[~stereo.valid]).all() and (stereo.depth[~stereo.valid] == 0).all()


def test_the_telecentric_top_view_sees_a_floor_at_its_height():
    from sim.render import telecentric_top_view
    from store.camera import pixel_grid

    camera = _scaled(N35, 2).left
    points = camera.lift(pixel_grid(camera.width, camera.height), np.full((camera.height, camera.width), 0.7))
    valid = np.ones(points.shape[:2], bool)
    valid[250:260, 220:230] = False  # a 10 px hole under the view's centre stays a hole in the render
    T_world_camera = np.eye(4)
    T_world_camera[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_world_camera[:3, 3] = (0.0, 0.0, 0.7)  # 0.7 m above a floor at world z = 0
    depth, ok, top, T_world_view = telecentric_top_view(
        points, valid, T_world_camera, (0.0, 0.0), (0.2, 0.1), 0.001, 0.3
    )
    assert (top.width, top.height) == (200, 100) and top.pixel_size_m == 0.001
    assert 0.97 < ok.mean() < 0.9999
    assert 40 < (~ok[40:60, 90:110]).sum() < 140, "about 9 mm x 9 mm of missing floor"
    np.testing.assert_allclose(depth[ok], 0.3, atol=1e-4)
    world = (
        top.lift(np.array([[0.0, 0.0], [199.0, 99.0]]), np.array([0.3, 0.3])) @ T_world_view[:3, :3].T
        + T_world_view[:3, 3]
    )
    np.testing.assert_allclose(world[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(world[:, :2]), [[0.0995, 0.0495]] * 2, atol=1e-9)
