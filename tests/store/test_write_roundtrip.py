"""Round trips: every writer, then the reader, gives back the same Scene (exact depth and camera)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from store.errors import ConfigError
from store.read import read_scene
from store.readers.common import from_metres, to_metres
from store.scene import Scene
from store.write import snap_to_file_grid, write_depth_png, write_ply, write_point_map_tiff, write_telecentric_tiff
from tests.store.scene_strategies import fixed_scene, scenes, snap_points

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def assert_same_geometry(read: Scene, original: Scene) -> None:
    assert read.camera == original.camera
    np.testing.assert_array_equal(read.valid, original.valid)
    np.testing.assert_array_equal(read.depth, original.depth)
    np.testing.assert_array_equal(read.T_world_camera, original.T_world_camera)


@SETTINGS
@given(scene=scenes("pinhole"))
def test_point_map_tiff_round_trip_is_exact(scene):
    with tempfile.TemporaryDirectory() as tmp:
        written = write_point_map_tiff(Path(tmp) / "scene.tiff", scene)
        read = read_scene(Path(tmp) / "scene.tiff")
    assert [p.name for p in written][:2] == ["scene.tiff", "scene_calib.json"]
    assert_same_geometry(read, scene)
    assert read.source.format == "pointmap-tiff"
    np.testing.assert_array_equal(read.points, snap_points(scene).points)
    if scene.intensity is None:
        assert read.intensity is None
    else:
        np.testing.assert_array_equal(read.intensity, scene.intensity)


@SETTINGS
@given(scene=scenes("pinhole", snap_mm=False, colour=False))
def test_point_map_tiff_of_any_float32_depth_is_within_one_ulp(scene):
    with tempfile.TemporaryDirectory() as tmp:
        write_point_map_tiff(Path(tmp) / "scene.tiff", scene)
        read = read_scene(Path(tmp) / "scene.tiff")
    np.testing.assert_array_max_ulp(read.depth, scene.depth, maxulp=1)
    again = Path(tempfile.mkdtemp()) / "again.tiff"
    write_point_map_tiff(again, read)
    np.testing.assert_array_equal(read_scene(again).depth, read.depth)  # read -> write -> read is exact


@given(values=st.lists(st.floats(0.0001220703125, 100.0, width=32), min_size=1, max_size=50))
def test_snap_to_file_grid_is_a_fixed_point_of_the_millimetre_conversion(values):
    snapped = snap_to_file_grid(np.array(values, dtype=np.float32))
    np.testing.assert_array_equal(to_metres(from_metres(snapped, 0.001), 0.001), snapped)


@SETTINGS
@given(scene=scenes("telecentric", colour=False), channels=st.sampled_from(["z", "xyz"]))
def test_telecentric_tiff_round_trip_is_exact(scene, channels):
    with tempfile.TemporaryDirectory() as tmp:
        write_telecentric_tiff(Path(tmp) / "render.tif", scene, channels=channels)
        read = read_scene(Path(tmp) / "render.tif")
    assert_same_geometry(read, scene)
    assert read.source.format == "telecentric-tiff"
    if channels == "xyz":
        np.testing.assert_array_equal(read.points, snap_points(scene).points)


@SETTINGS
@given(scene=scenes("pinhole", colour=False), scale=st.sampled_from([0.001, 0.0001, 0.001 / 32, 0.0005]))
def test_depth_png_round_trip_is_exact_for_multiples_of_the_scale(scene, scale):
    counts = np.clip(np.rint(scene.depth / scale), 1, 65535)
    depth = np.where(scene.valid, to_metres(counts, scale), np.float32(0)).astype(np.float32)
    scene = Scene(depth, scene.valid, scene.camera, scene.source, scene.T_world_camera)
    with tempfile.TemporaryDirectory() as tmp:
        write_depth_png(Path(tmp) / "depth.png", scene, depth_scale_m=scale)
        read = read_scene(Path(tmp) / "depth.png")
    assert_same_geometry(read, scene)
    assert read.source.format == "depth-png"


@SETTINGS
@given(scene=scenes("pinhole", colour=True))
def test_ply_round_trip_projects_back_onto_the_same_pixels(scene):
    with tempfile.TemporaryDirectory() as tmp:
        write_ply(Path(tmp) / "cloud.ply", scene)
        read = read_scene(Path(tmp) / "cloud.ply")
    assert_same_geometry(read, scene)
    assert read.intensity is not None and scene.intensity is not None
    rgb = scene.intensity if scene.intensity.ndim == 3 else np.repeat(scene.intensity[..., None], 3, axis=2)
    np.testing.assert_array_equal(read.intensity[scene.valid], rgb[scene.valid])


@SETTINGS
@given(scene=scenes("telecentric", colour=False))
def test_ply_round_trip_through_a_telecentric_camera(scene):
    with tempfile.TemporaryDirectory() as tmp:
        write_ply(Path(tmp) / "cloud.ply", scene)
        read = read_scene(Path(tmp) / "cloud.ply")
    assert_same_geometry(read, scene)


def _one_scene(model: str = "pinhole") -> Scene:
    return fixed_scene(model)


def test_depth_png_refuses_depths_outside_16_bits_and_writes_nothing(tmp_path):
    scene = _one_scene()
    with pytest.raises(ConfigError, match="16 bits"):
        write_depth_png(tmp_path / "d.png", scene, depth_scale_m=1e-6)
    assert list(tmp_path.iterdir()) == []


def test_a_failing_writer_leaves_nothing_behind(tmp_path, monkeypatch):
    import store.write

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(store.write.tifffile, "imwrite", broken)
    with pytest.raises(OSError, match="disk full"):
        write_point_map_tiff(tmp_path / "scene.tiff", _one_scene())
    assert list(tmp_path.iterdir()) == []


def test_point_map_tiff_needs_a_pinhole_camera(tmp_path):
    with pytest.raises(ConfigError, match="pinhole"):
        write_point_map_tiff(tmp_path / "x.tiff", _one_scene("telecentric"))
    with pytest.raises(ConfigError, match="telecentric"):
        write_telecentric_tiff(tmp_path / "x.tiff", _one_scene("pinhole"))
    assert list(tmp_path.iterdir()) == []


def test_point_map_tiff_sidecar_is_an_ensenso_camera_node_with_column_major_k(tmp_path):
    import json

    scene = _one_scene()
    write_point_map_tiff(tmp_path / "s.tiff", scene)
    node = json.loads((tmp_path / "s_calib.json").read_text())
    K = np.array(node["Calibration"]["Stereo"]["Left"]["Camera"]).T
    np.testing.assert_array_equal(K, scene.camera.K)
    assert node["Sensor"]["Size"] == [scene.width, scene.height]


def test_written_files_get_the_usual_permissions_not_mkstemps_0600(tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        paths = write_point_map_tiff(tmp_path / "scene.tiff", _one_scene())
    finally:
        os.umask(old)
    assert paths
    for path in paths:
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
