"""Stereo matching reaches every column both cameras see, for any disparity range (issue 17).

Synthetic file cameras (identity rectification, a textured fronto-parallel plane of known
disparity at either end or the middle of the range): depth in every column that both cameras see, up to 4 px of the matching resolution (half the matching window and one)
from an image's edge, and none in columns only the left camera sees (up to 1 px of sub-pixel slack).
"""

from __future__ import annotations

import numpy as np
import pytest

from store.read import read_scene
from store.readers import ensenso
from tests.store.stereo_pairs import camera_json, expected_depth_m, write_file_camera

#: (name, disparities at full size (the range's ends and its middle), MinimumDisparity, NumberOfDisparities)
RANGES = [
    ("negative", [-92, -64, -36], -96, 64),
    ("positive", [12, 40, 68], 8, 64),
    ("straddling", [-28, 0, 28], -32, 64),
]
CASES = [(name, d, min_d, num_d) for name, ds, min_d, num_d in RANGES for d in ds]


@pytest.mark.parametrize("scaling", [1.0, 0.5])
@pytest.mark.parametrize(("name", "d", "min_d", "num_d"), CASES, ids=[f"{c[0]}{c[1]}" for c in CASES])
def test_depth_reaches_every_column_both_cameras_see(tmp_path, scaling, name, d, min_d, num_d):
    scene = read_scene(write_file_camera(tmp_path / name, [d], min_d, num_d, scaling))
    width = scene.width
    inner = np.arange(8, scene.height - 8)  # away from the top and bottom rows
    cols = np.arange(width)
    both = (cols - d >= 0) & (cols - d <= width - 1)  # the right camera sees column x at x - d
    # a matching window reaching past an image's edge matches worse: half the 7 px window and one
    # more px of the matching resolution
    margin = round(4 / scaling)
    inner_cols = both & (cols - d >= margin) & (cols - d <= width - 1 - margin) & (cols >= margin)
    inner_cols &= cols <= width - 1 - margin
    valid = scene.valid[inner]
    missing = np.flatnonzero(inner_cols & (valid.mean(axis=0) < 0.9))
    assert len(missing) == 0, f"columns without depth {missing}"
    error = np.abs(scene.depth[inner][:, inner_cols][valid[:, inner_cols]] / expected_depth_m(d, min_d) - 1)
    assert np.quantile(error, 0.99) < 0.02 and error.max() < 0.05  # 1 px of disparity is about 2 %


@pytest.mark.parametrize(("min_d", "num_d"), [(-96, 64), (8, 64), (-32, 64), (0, 16)])
def test_canvas_puts_every_column_inside_sgbms_band_with_a_range_from_zero(min_d, num_d):
    calib = _calibration(min_d, num_d)
    where = ensenso.canvas(calib, pad=True)
    low = min_d + where.left - where.right
    assert low == 0
    first, end = max(low + num_d, 0), where.width + min(low, 0)  # OpenCV's band of matched columns
    assert (first, end) == (where.left, where.left + 256)


def test_padding_off_in_the_json_keeps_opencvs_border(tmp_path):
    folder = write_file_camera(tmp_path / "nopad", [-64], -96, 64, 1.0)
    node_path = folder / "cap_calib.json"
    node_path.write_text(node_path.read_text().replace('"Padding": true', '"Padding": false'))
    scene = read_scene(folder)
    assert not scene.valid[:, 256 - 96 :].any()  # SGBM leaves the last -MinimumDisparity columns


def _calibration(min_d: int, num_d: int) -> ensenso.StereoCalibration:
    eye = np.eye(3)
    return ensenso.StereoCalibration(
        size=(256, 96), K=(eye, eye), D=(np.zeros(5), np.zeros(5)), R=(eye, eye), P=(eye, eye), Q=np.eye(4),
        scaling=1.0, min_disparity=min_d, num_disparities=num_d, uniqueness_ratio=10, speckle_window=0,
        speckle_range=1, median_radius=0,
    )  # fmt: skip


def test_filling_fills_small_flat_holes_only():
    disp = np.full((40, 60), 10.0, np.float32)
    valid = np.ones((40, 60), bool)
    valid[10:13, 10:13] = False  # small, flat border: filled with the border's mean
    valid[20:35, 30:50] = False  # 300 px: too large
    valid[0:3, 55:60] = False  # touches the image border
    disp[5:8, 40:45] = 30.0
    valid[6, 42] = False  # a one-pixel hole inside a plateau of 30: filled with 30
    filled, now = ensenso.fill_holes(disp, valid, max_area=150, border_spread=3)
    assert now[10:13, 10:13].all() and np.allclose(filled[10:13, 10:13], 10.0)
    assert not now[20:35, 30:50].any() and not now[0:3, 55:60].any()
    assert now[6, 42] and filled[6, 42] == 30.0


def test_filling_leaves_a_hole_whose_border_spans_more_than_the_spread():
    disp = np.tile(np.arange(20, dtype=np.float32), (20, 1))  # the border of a 5 px wide hole spans 6 px
    valid = np.ones((20, 20), bool)
    valid[8:11, 8:13] = False
    _, now = ensenso.fill_holes(disp, valid, max_area=150, border_spread=3)
    assert not now[8:11, 8:13].any()


@pytest.mark.parametrize(
    ("scaled", "expected"),
    [((-191, 256), (-191, 256)), ((-100, 256), (-190, 256)), (None, (-190, 256))],
    ids=["given", "stale", "absent"],
)
def test_the_json_scaled_range_is_used_where_it_agrees_with_scaling(tmp_path, scaled, expected):
    node = camera_json(256, 96, -380, 512, 0.5, offset=400.0)
    node["Sensor"]["Size"] = [1280, 1024]
    if scaled is not None:
        matching = node["Parameters"]["DisparityMap"]["StereoMatching"]
        matching["ScaledMinimumDisparity"], matching["ScaledNumberOfDisparities"] = scaled
    calib = ensenso.parse_calibration(node, "test")
    assert (calib.min_disparity, calib.num_disparities) == expected
