"""Property tests of the camera models: project and lift are inverse to each other."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from store.camera import PinholeCamera, TelecentricCamera, camera_from_dict
from store.errors import ConfigError

finite = st.floats(-1.0, 1.0, allow_nan=False)
depths = st.floats(0.05, 3.0, allow_nan=False)


@given(x=finite, y=finite, z=depths, fx=st.floats(100, 3000), cx=st.floats(0, 1280))
def test_pinhole_project_then_lift_round_trips(x, y, z, fx, cx):
    cam = PinholeCamera(1280, 1024, fx, fx * 1.01, cx, 512.0)
    p = np.array([x, y, z])
    assert np.allclose(cam.lift(cam.project(p), p[2]), p, atol=1e-9)


@given(x=finite, y=finite, z=depths, ps=st.floats(1e-4, 5e-3))
def test_telecentric_project_then_lift_round_trips(x, y, z, ps):
    cam = TelecentricCamera(640, 480, ps, 320.0, 240.0)
    p = np.array([x, y, z])
    assert np.allclose(cam.lift(cam.project(p), p[2]), p, atol=1e-9)


def test_pinhole_rays_pass_through_lifted_points():
    cam = PinholeCamera(640, 480, 500.0, 500.0, 320.0, 240.0)
    uv = np.array([[0.0, 0.0], [320.0, 240.0], [639.0, 479.0]])
    origins, dirs = cam.rays(uv)
    assert np.allclose(np.linalg.norm(dirs, axis=-1), 1.0)
    pts = cam.lift(uv, np.full(3, 0.7))
    along = origins + dirs * (0.7 / dirs[:, 2:3])
    assert np.allclose(along, pts)


def test_telecentric_rays_are_parallel_to_the_view_axis():
    cam = TelecentricCamera(10, 10, 0.001)
    _, dirs = cam.rays(np.array([[0.0, 0.0], [9.0, 9.0]]))
    assert np.array_equal(dirs, [[0, 0, 1], [0, 0, 1]])


@pytest.mark.parametrize(
    "cam", [PinholeCamera(64, 48, 50.0, 51.0, 31.5, 23.5), TelecentricCamera(64, 48, 0.002, 1.0, 2.0)]
)
def test_camera_dict_round_trip(cam):
    assert camera_from_dict(cam.to_dict()) == cam


def test_bad_camera_values_name_the_field():
    with pytest.raises(ConfigError, match="fx"):
        PinholeCamera(64, 48, -1.0, 50.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match="pixel_size_m"):
        TelecentricCamera(64, 48, 0.0)
    with pytest.raises(ConfigError, match="missing fy"):
        camera_from_dict({"model": "pinhole", "width": 1, "height": 1, "fx": 1, "cx": 0, "cy": 0})
