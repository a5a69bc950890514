"""Crops: the image <-> crop affine maps, orientation, normalisation, and the three resamplers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.crops import CropConfig, apply_affines, crop_affines, extract_crops, invert_affines
from model.rectangles import GraspRectangles
from store.errors import ConfigError
from tests.model.synthetic import camera, scene_from_depth

angles = st.floats(-np.pi, np.pi, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    cu=st.floats(-100, 1500),
    cv=st.floats(-100, 1200),
    psi=angles,
    scale=st.floats(0.2, 8.0),
    size=st.integers(8, 200),
    pts=st.lists(st.tuples(st.floats(-50, 250), st.floats(-50, 250)), min_size=1, max_size=5),
)
def test_crop_image_mapping_round_trips(cu, cv, psi, scale, size, pts):
    i2c, c2i = crop_affines(np.array([[cu, cv]]), np.array([psi]), np.array([scale]), size)
    crop = np.array(pts, dtype=np.float64)[None]
    back = apply_affines(i2c, apply_affines(c2i, crop))
    assert np.max(np.abs(back - crop)) < 1e-6
    image = crop * 5 + 10
    assert np.max(np.abs(apply_affines(c2i, apply_affines(i2c, image)) - image)) < 1e-6
    assert np.allclose(invert_affines(i2c), c2i, atol=1e-9)


def test_crop_centre_is_the_grasp_centre_and_x_is_the_closing_direction():
    psi = np.array([0.3, -1.2])
    centre = np.array([[100.0, 50.0], [7.0, 9.0]])
    _, c2i = crop_affines(centre, psi, np.array([2.0, 0.5]), 64)
    c0 = np.full((2, 2), 31.5)
    assert np.allclose(apply_affines(c2i, c0), centre)
    step = apply_affines(c2i, c0 + np.array([1.0, 0.0])) - centre
    assert np.allclose(step, np.stack([np.cos(psi), np.sin(psi)], 1) * [[2.0], [0.5]])
    down = apply_affines(c2i, c0 + np.array([0.0, 1.0])) - centre  # crop +y is image +v rotated by ψ: no mirror
    assert np.allclose(down, np.stack([-np.sin(psi), np.cos(psi)], 1) * [[2.0], [0.5]])


def _bar_scene(psi: float, centre=(320.0, 240.0), half_width_px: float = 6.0):
    """Floor at 0.6 m with a raised bar (0.56 m) through ``centre`` along the direction ψ."""
    cam = camera()
    v, u = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
    across = -(u - centre[0]) * np.sin(psi) + (v - centre[1]) * np.cos(psi)
    depth = np.where(np.abs(across) <= half_width_px, 0.56, 0.6)
    return scene_from_depth(depth, cam)


def _grasps(scene, centre, psi, z):
    return GraspRectangles(
        center_uv=np.array([centre]),
        center_m=scene.camera.lift(np.array([centre]), np.array([z])),
        angle_rad=np.array([psi]),
        width_px=np.array([20.0]),
        finger_px=np.array([8.0]),
    )


@pytest.mark.parametrize("method", ["warp_affine", "remap", "grid_sample"])
@pytest.mark.parametrize("psi", [0.0, 0.7, -1.3])
def test_a_bar_along_the_closing_direction_is_horizontal_in_the_crop(psi, method):
    scene = _bar_scene(psi)
    config = CropConfig(size_px=32, extent=32.0, scale="pixel", depth_range_m=0.02)
    crops = extract_crops(scene, _grasps(scene, (320.0, 240.0), psi, 0.56), config, method=method)
    img = crops.images[0, 0]
    assert crops.images.shape == (1, 1, 32, 32) and crops.images.dtype == np.float32
    assert np.allclose(img[14:18, :], 0.0, atol=1e-4)  # the bar, at the centre's depth
    assert np.allclose(img[:8, :], -1.0) and np.allclose(img[-8:, :], -1.0)  # 4 cm below: clipped to -1


def test_height_normalisation_and_holes():
    cam = camera()
    depth = np.full((cam.height, cam.width), 0.6)
    depth[:, 330:] = 0.59  # 1 cm nearer the camera right of u = 330
    valid = np.ones(depth.shape, bool)
    valid[:, :300] = False  # a hole left of u = 300
    scene = scene_from_depth(depth, cam, valid)
    config = CropConfig(size_px=81, extent=81.0, scale="pixel", depth_range_m=0.02, invalid_value=-7.0)
    img = extract_crops(scene, _grasps(scene, (320.0, 100.0), 0.0, 0.6), config).images[0, 0]
    assert np.allclose(img[:, 50:], 0.5)  # (0.60 - 0.59) / 0.02
    assert np.allclose(img[:, 22:29], 0.0)
    assert np.all(img[:, :20] == -7.0)
    top = extract_crops(scene, _grasps(scene, (320.0, 0.0), 0.0, 0.6), config).images[0, 0]
    assert np.all(top[:35] == -7.0)  # outside the image


def test_metric_scale_spans_the_extent_at_the_centre_depth():
    scene = _bar_scene(0.0)
    config = CropConfig(size_px=50, extent=0.05)
    z = 0.5
    crops = extract_crops(scene, _grasps(scene, (320.0, 240.0), 0.0, z), config)
    ends = crops.to_image(np.array([[[-0.5, 24.5], [49.5, 24.5]]]))[0]
    span_m = (ends[1, 0] - ends[0, 0]) * z / scene.camera.fx
    assert span_m == pytest.approx(0.05)


def test_resamplers_agree():
    rng = np.random.default_rng(1)
    cam = camera()
    depth = 0.5 + 0.05 * rng.random((cam.height, cam.width))
    scene = scene_from_depth(depth, cam, rng.random(depth.shape) > 0.2)
    n = 40
    uv = rng.uniform([0, 0], [640, 480], (n, 2))
    rects = GraspRectangles(uv, cam.lift(uv, np.full(n, 0.52)), rng.uniform(-2, 2, n), np.full(n, 9.0), np.ones(n))
    config = CropConfig(size_px=24, extent=0.04)
    out = {m: extract_crops(scene, rects, config, method=m).images for m in ("warp_affine", "remap", "grid_sample")}
    for m in ("remap", "grid_sample"):
        both = (out[m] != -1) & (out["warp_affine"] != -1)
        assert both.mean() > 0.2
        assert np.abs(out[m] - out["warp_affine"])[both].max() < 1e-3
        assert ((out[m] == -1) != (out["warp_affine"] == -1)).mean() < 0.01


def test_no_candidates_give_an_empty_batch():
    scene = _bar_scene(0.0)
    rects = GraspRectangles(np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0))
    assert extract_crops(scene, rects, CropConfig(size_px=16, extent=0.02)).images.shape == (0, 1, 16, 16)


def test_config_round_trips_and_names_bad_fields():
    config = CropConfig(size_px=64, extent=0.09, depth_range_m=0.04)
    assert CropConfig.from_dict(config.to_dict()) == config
    assert CropConfig.for_gripper(0.06).extent == pytest.approx(0.09)
    for bad, field in [
        ({"size_px": 3, "extent": 1.0}, "size_px"),
        ({"size_px": 64, "extent": -1.0}, "extent"),
        ({"size_px": 64, "extent": 1.0, "scale": "inch"}, "scale"),
        ({"size_px": 64, "extent": 1.0, "depth_range_m": 0}, "depth_range_m"),
        ({"size_px": 64, "extent": 1.0, "colour": 1}, "colour"),
        ({"extent": 1.0}, "size_px"),
    ]:
        with pytest.raises(ConfigError, match=field):
            CropConfig.from_dict(bad)


def test_validity_channel_tells_holes_from_free_space():
    cam = camera()
    depth = np.full((cam.height, cam.width), 0.6)
    valid = np.ones(depth.shape, bool)
    valid[:, :300] = False  # a stereo shadow left of u = 300
    depth[:, 340:] = 0.65  # free space 5 cm below right of u = 340
    scene = scene_from_depth(depth, cam, valid)
    config = CropConfig(size_px=81, extent=81.0, scale="pixel", depth_range_m=0.05, invalid_value=0.0,
                        encoding="height+validity")  # fmt: skip
    crops = extract_crops(scene, _grasps(scene, (320.0, 100.0), 0.0, 0.6), config)
    height, share = crops.images[0]
    assert crops.images.shape == (1, 2, 81, 81) and config.channels == 2
    assert np.all(share[:, :19] == 0.0) and np.all(height[:, :19] == 0.0), "the hole: no depth, height 0"
    assert np.allclose(share[:, 22:], 1.0) and np.allclose(height[:, 62:], -1.0), "free space: valid, far below"
    top = extract_crops(scene, _grasps(scene, (320.0, 0.0), 0.0, 0.6), config).images[0]
    assert np.all(top[1, :35] == 0.0), "outside the image is no depth either"


def test_area_filter_averages_noise_that_point_sampling_aliases():
    rng = np.random.default_rng(3)
    cam = camera()
    depth = 0.6 + rng.normal(0.0, 0.004, (cam.height, cam.width))  # 4 mm of stereo noise per pixel
    valid = rng.random(depth.shape) > 0.3
    scene = scene_from_depth(depth, cam, valid)
    rects = _grasps(scene, (320.0, 240.0), 0.4, 0.6)
    plain = CropConfig(size_px=16, extent=96.0, scale="pixel", depth_range_m=0.02, invalid_value=0.0,
                       encoding="height+validity")  # fmt: skip
    filtered = CropConfig(**{**plain.to_dict(), "antialias": True})
    a = extract_crops(scene, rects, plain).images[0]
    b = extract_crops(scene, rects, filtered).images[0]
    assert np.std(b[0]) < 0.4 * np.std(a[0][a[1] == 1.0]), "a 6 x 6 box averages the noise down"
    assert abs(float(b[1].mean()) - 0.7) < 0.05 and np.all(b[1] > 0.3), "validity is the valid share of the box"
    assert abs(float(b[0].mean())) < 0.05, "the average height is the surface's"


def test_version2_config_round_trips_and_old_dicts_read_as_version1():
    config = CropConfig.version2(48, 0.12)
    assert CropConfig.from_dict(config.to_dict()) == config and config.channels == 2 and config.antialias
    old = {"size_px": 48, "extent": 0.12, "scale": "metric", "depth_range_m": 0.05, "invalid_value": -1.0}
    legacy = CropConfig.from_dict(old)
    assert legacy.encoding == "height" and not legacy.antialias and legacy.channels == 1
    with pytest.raises(ConfigError, match="encoding"):
        CropConfig(size_px=48, extent=0.1, encoding="rgb")  # type: ignore[arg-type]


def test_display_height_draws_unmeasured_pixels_as_holes():
    from model.crops import display_height

    crops = np.zeros((2, 2, 4, 4), np.float32)
    crops[:, 0] = 0.3
    crops[:, 1] = 1.0
    crops[0, 1, :2] = 0.2  # mostly no depth in the top half of the first crop
    shown = display_height(crops)
    assert shown.shape == (2, 4, 4) and np.all(shown[0, :2] == -1.0) and np.allclose(shown[0, 2:], 0.3)
    assert np.allclose(shown[1], 0.3)
    np.testing.assert_array_equal(display_height(crops[:, :1]), crops[:, 0])


def test_crops_from_cached_sources_equal_those_cut_afresh():
    from model.crops import CropConfig, CropSources, extract_crops
    from tests.annotator.synthetic import box_candidates, box_scene

    scene = box_scene(0)
    candidates = box_candidates(scene)
    config = CropConfig.for_gripper(0.06)
    sources = CropSources(scene.depth, scene.valid)
    fresh = extract_crops(scene, candidates, config)
    for _ in range(2):  # the second cut reads the cached sources
        cached = extract_crops(scene, candidates, config, sources=sources)
        np.testing.assert_array_equal(cached.images, fresh.images)
