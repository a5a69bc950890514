"""Z-buffer projection of unorganized clouds (property test) and the sidecar layouts."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from store.camera import PinholeCamera, TelecentricCamera
from store.errors import SceneFormatError
from store.readers import sidecar
from store.readers.projection import fit_telecentric_view, project_to_depth


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 200), telecentric=st.booleans())
def test_each_pixel_keeps_the_nearest_point_that_lands_on_it(seed, n, telecentric):
    rng = np.random.default_rng(seed)
    points = np.stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n), rng.uniform(0.2, 1.0, n)], axis=1)
    points[rng.random(n) < 0.1] = np.nan
    camera = TelecentricCamera(9, 7, 0.025, 4.0, 3.0) if telecentric else PinholeCamera(9, 7, 30.0, 30.0, 4.0, 3.0)
    depth, _ = project_to_depth(points.astype(np.float32), camera)
    expected = np.zeros((7, 9), dtype=np.float32)
    for p in points[np.isfinite(points).all(axis=1)].astype(np.float32):  # brute force reference
        u, v = np.rint(camera.project(p.astype(np.float64))).astype(int)
        if 0 <= u < 9 and 0 <= v < 7 and (expected[v, u] == 0 or p[2] < expected[v, u]):
            expected[v, u] = p[2]
    np.testing.assert_array_equal(depth, expected)


def test_fitted_telecentric_view_covers_the_cloud():
    points = np.array([[-0.05, 0.02, 0.5], [0.03, -0.01, 0.6], [np.nan, 0, 0]])
    camera = fit_telecentric_view(points, 0.001)
    uv = camera.project(points[:2])
    assert (uv >= 0).all() and (uv[:, 0] < camera.width).all() and (uv[:, 1] < camera.height).all()


@pytest.mark.parametrize(
    "data",
    [
        {"fx": 500.0, "fy": 501.0, "cx": 3.0, "cy": 2.0, "width": 8, "height": 6},
        {"K": [[500.0, 0, 3.0], [0, 501.0, 2.0], [0, 0, 1]], "width": 8, "height": 6},
        {"k": [500.0, 0, 3.0, 0, 501.0, 2.0, 0, 0, 1], "image_width": 8, "image_height": 6},
        {"model": "pinhole", "fx": 500.0, "fy": 501.0, "cx": 3.0, "cy": 2.0, "width": 8, "height": 6},
        {"Calibration": {"Stereo": {"Left": {"Camera": [[500.0, 0, 0], [0, 501.0, 0], [3.0, 2.0, 1]]}}},
         "Sensor": {"Size": [8, 6]}},
    ],
)  # fmt: skip
def test_every_sidecar_layout_gives_the_same_pinhole_camera(tmp_path, data):
    (tmp_path / "scene.json").write_text(json.dumps(data))
    found = sidecar.find(tmp_path / "scene.png")
    assert found is not None and found.intrinsics is not None
    assert found.intrinsics.camera(8, 6) == PinholeCamera(8, 6, 500.0, 501.0, 3.0, 2.0)
    assert (found.intrinsics.width, found.intrinsics.height) == (8, 6)


def test_sidecar_with_half_the_pinhole_keys_names_the_missing_ones(tmp_path):
    (tmp_path / "scene.json").write_text(json.dumps({"fx": 1.0, "fy": 1.0}))
    with pytest.raises(SceneFormatError, match="missing cx, cy"):
        sidecar.find(tmp_path / "scene.png")


def test_sidecar_that_is_not_json_is_reported(tmp_path):
    (tmp_path / "scene.json").write_text("{not json")
    with pytest.raises(SceneFormatError, match=r"scene\.json: not valid JSON"):
        sidecar.find(tmp_path / "scene.png")


def test_folder_level_camera_info_yaml_is_found(tmp_path):
    (tmp_path / "camera_info.yaml").write_text("fx: 10.0\nfy: 11.0\ncx: 1.0\ncy: 2.0\ndepth_scale_m: 0.001\n")
    found = sidecar.find(tmp_path / "any.png")
    assert found is not None and found.depth_scale_m == 0.001 and found.intrinsics.fy == 11.0
