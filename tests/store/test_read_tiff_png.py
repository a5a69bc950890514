"""TIFF (point map, telecentric, float depth) and 16-bit PNG readers; sidecars; find_scenes."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import tifffile

from store.camera import PinholeCamera, TelecentricCamera
from store.errors import SceneFormatError
from store.read import ReadOptions, find_scenes, read_scene
from store.readers import ensenso_json
from store.write import write_depth_png, write_point_map_tiff, write_telecentric_tiff
from tests.conftest import CORNELL_TIFF, REAL, require_real
from tests.store.scene_strategies import fixed_scene

CORNELL_CAMERA = PinholeCamera(640, 480, 585.6, 585.6, 320.0, 240.0)


@pytest.mark.real_data
def test_cornell_float_tiff_is_a_depth_image_in_metres_with_the_given_intrinsics():
    scene = read_scene(require_real(CORNELL_TIFF), ReadOptions(camera=CORNELL_CAMERA))
    assert scene.source.format == "depth-tiff" and scene.camera == CORNELL_CAMERA
    assert (scene.width, scene.height) == (640, 480) and scene.depth.dtype == np.float32
    assert 0.5 < float(np.median(scene.depth[scene.valid])) < 2.0
    raw = tifffile.imread(CORNELL_TIFF)
    np.testing.assert_array_equal(scene.depth[scene.valid], raw[scene.valid])


@pytest.mark.real_data
def test_one_channel_float_tiff_without_intrinsics_asks_for_them():
    with pytest.raises(SceneFormatError, match="one-channel float TIFF is a depth image"):
        read_scene(require_real(CORNELL_TIFF))


def point_map_mm(h: int = 6, w: int = 8) -> tuple[np.ndarray, PinholeCamera]:
    camera = PinholeCamera(w, h, 400.0, 400.0, 3.5, 2.5)
    scene = fixed_scene("pinhole", h, w)
    depth = np.full((h, w), 0.6, dtype=np.float32)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    pts = camera.lift(np.stack([u, v], -1), depth).astype(np.float32) * 1000
    pts[~scene.valid] = np.nan
    return pts, camera


def test_point_map_without_sidecar_recovers_the_pinhole_intrinsics(tmp_path):
    pts, camera = point_map_mm()
    tifffile.imwrite(tmp_path / "pm.tiff", pts, photometric="rgb")
    scene = read_scene(tmp_path / "pm.tiff")
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(scene.camera, name) == pytest.approx(getattr(camera, name), rel=1e-5, abs=1e-4)
    np.testing.assert_allclose(scene.depth[scene.valid], 0.6, rtol=1e-6)


def test_point_map_in_the_link_frame_is_brought_back_to_the_camera_frame(tmp_path):
    pts, camera = point_map_mm()
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.3, -0.2, 1.0]))[0]
    T[:3, 3] = [0.1, -0.2, 0.3]
    world = (pts.astype(np.float64) / 1000) @ T[:3, :3].T + T[:3, 3]
    tifffile.imwrite(tmp_path / "pm.tiff", (world * 1000).astype(np.float32), photometric="rgb")
    node = {
        "Calibration": {"Stereo": {"Left": {"Camera": ensenso_json.column_major(camera.K)}}},
        "Sensor": {"Size": [camera.width, camera.height]},
        "Link": ensenso_json.matrix_to_link(T, "Workspace"),
    }
    (tmp_path / "pm_calib.json").write_text(json.dumps(node))
    scene = read_scene(tmp_path / "pm.tiff")
    assert scene.camera == camera
    np.testing.assert_allclose(scene.T_world_camera, T, atol=1e-12)
    np.testing.assert_allclose(scene.depth[scene.valid], 0.6, atol=2e-6)


def test_all_nan_point_map_is_reported(tmp_path):
    tifffile.imwrite(tmp_path / "nan.tiff", np.full((4, 5, 3), np.nan, dtype=np.float32), photometric="rgb")
    with pytest.raises(SceneFormatError, match="no valid pixel"):
        read_scene(tmp_path / "nan.tiff")


def test_truncated_tiff_is_reported(tmp_path):
    scene = fixed_scene()
    write_point_map_tiff(tmp_path / "full.tiff", scene)
    data = (tmp_path / "full.tiff").read_bytes()
    (tmp_path / "cut.tiff").write_bytes(data[: len(data) // 3])
    with pytest.raises(SceneFormatError, match=r"cut\.tiff"):
        read_scene(tmp_path / "cut.tiff")


def test_integer_tiff_is_reported(tmp_path):
    tifffile.imwrite(tmp_path / "int.tiff", np.zeros((4, 5), dtype=np.uint16))
    with pytest.raises(SceneFormatError, match="expected a float TIFF"):
        read_scene(tmp_path / "int.tiff")


def test_eight_bit_png_is_the_wrong_bit_depth(tmp_path):
    cv2.imwrite(str(tmp_path / "grey.png"), np.zeros((4, 5), dtype=np.uint8))
    with pytest.raises(SceneFormatError, match="expected a 16-bit single-channel depth PNG, got 8-bit grey"):
        read_scene(tmp_path / "grey.png", ReadOptions(camera=CORNELL_CAMERA, depth_scale_m=0.001))


def test_depth_png_with_a_ros_camera_info_yaml(tmp_path):
    counts = np.array([[0, 1000], [2000, 65535]], dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), counts)
    (tmp_path / "d.yaml").write_text(
        "image_width: 2\nimage_height: 2\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [500.0, 0.0, 0.5, 0.0, 501.0, 0.5, 0.0, 0.0, 1.0]\ndepth_scale_mm: 0.03125\n"
    )
    scene = read_scene(tmp_path / "d.png")
    assert scene.camera == PinholeCamera(2, 2, 500.0, 501.0, 0.5, 0.5)
    np.testing.assert_allclose(scene.depth, counts * 0.03125e-3, rtol=1e-7)
    assert not scene.valid[0, 0] and scene.valid.sum() == 3


def test_depth_png_without_a_scale_asks_for_one(tmp_path):
    cv2.imwrite(str(tmp_path / "d.png"), np.ones((2, 2), dtype=np.uint16))
    with pytest.raises(SceneFormatError, match="--depth-scale-m"):
        read_scene(tmp_path / "d.png", ReadOptions(camera=CORNELL_CAMERA))


def test_unknown_extension_and_missing_file(tmp_path):
    (tmp_path / "scene.xyz").write_text("1 2 3\n")
    with pytest.raises(SceneFormatError, match=r"unknown scene extension '\.xyz'"):
        read_scene(tmp_path / "scene.xyz")
    with pytest.raises(SceneFormatError, match="no such file"):
        read_scene(tmp_path / "absent.tiff")


def test_find_scenes_skips_sidecars_images_and_ground_truth(tmp_path):
    scene = fixed_scene()
    write_point_map_tiff(tmp_path / "a" / "one.tiff", scene)  # + one_calib.json, one_left.png
    write_depth_png(tmp_path / "b" / "two.png", scene, 0.001)  # + two.json
    write_telecentric_tiff(tmp_path / "b" / "three.tif", fixed_scene("telecentric"))
    (tmp_path / "b" / "two.gt.json").write_text("{}")
    np.savez(tmp_path / "b" / "two_gt.npz", x=np.zeros(1))
    cv2.imwrite(str(tmp_path / "b" / "two_gt.png"), np.zeros((2, 2), dtype=np.uint16))
    (tmp_path / "b" / ".hidden.tiff").write_bytes(b"")
    found = [p.relative_to(tmp_path).as_posix() for p in find_scenes(tmp_path)]
    assert found == ["a/one.tiff", "b/three.tif", "b/two.png"]
    assert all(read_scene(tmp_path / p) is not None for p in found)


@pytest.mark.real_data
def test_find_scenes_in_the_shared_real_data():
    found = [p.relative_to(REAL).as_posix() for p in find_scenes(require_real(REAL))]
    assert found == [  # the colour and mask PNGs beside the ARC depth PNGs are no scenes (no sidecar of their own)
        "arc/arc_pj_cam0.depth.png",
        "arc/arc_pj_cam1.depth.png",
        "arc/arc_suction_test.depth.png",
        "cornell/pcd0100d.tiff",
        "ensenso_n35_bins/13126031178767_150457.zip",
        "pcl/head_segment_unorganized.pcd",
        "pcl/table_scene_mug_stereo_textured.pcd",
    ]


def test_folder_that_is_not_a_file_camera_is_not_a_scene(tmp_path):
    (tmp_path / "notes.txt").write_text("not a capture")
    with pytest.raises(SceneFormatError, match="not an Ensenso file camera") as error:
        read_scene(tmp_path)
    assert str(tmp_path) in str(error.value) and "\n" not in str(error.value)  # one line naming the folder
    assert find_scenes(tmp_path) == []  # and the folder's search finds no scene in it


def world_render(h: int = 5, w: int = 7, ps: float = 0.0005, rows_along_minus_y: bool = True) -> np.ndarray:
    """An Ensenso-like xyz render in world millimetres: a ramp rising along x, z up."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x = 0.1 + u * ps
    y = 0.2 + (-v if rows_along_minus_y else v) * ps
    z = 0.05 + 0.002 * u
    world = np.stack([x, y, z], axis=-1) * 1000
    world[1, 2] = np.nan
    return world.astype(np.float32)


@pytest.mark.parametrize("rows_along_minus_y", [True, False])
def test_world_xyz_render_becomes_a_downward_camera_recovering_the_pixel_size(tmp_path, rows_along_minus_y):
    world = world_render(rows_along_minus_y=rows_along_minus_y)
    tifffile.imwrite(tmp_path / "render.tiff", world, photometric="rgb")
    scene = read_scene(tmp_path / "render.tiff")
    assert scene.source.format == "telecentric-tiff" and isinstance(scene.camera, TelecentricCamera)
    assert scene.camera.pixel_size_m == pytest.approx(0.0005, rel=1e-5)
    np.testing.assert_allclose(scene.T_world_camera[:3, 2], [0, 0, -1])  # looking down
    assert np.linalg.det(scene.T_world_camera[:3, :3]) == pytest.approx(1.0)
    # camera points map back to the file's world points (flipped vertically when rows run along +y)
    expected = world[::-1] if not rows_along_minus_y else world
    back = scene.valid_points().astype(np.float64) @ scene.T_world_camera[:3, :3].T + scene.T_world_camera[:3, 3]
    np.testing.assert_allclose(back * 1000, expected[scene.valid], atol=1e-3)
    # higher points are nearer the camera; pixels project back where they are
    z = scene.depth
    assert z[0, 0] > z[0, -1] > 0
    uv = scene.camera.project(scene.valid_points().astype(np.float64))
    v, u = np.nonzero(scene.valid)
    np.testing.assert_allclose(uv, np.stack([u, v], axis=1), atol=1e-3)


def test_world_z_render_with_the_pixel_size_given_has_heights_turned_into_depth(tmp_path):
    heights_mm = np.array([[10.0, 20.0], [30.0, np.nan]], dtype=np.float32)
    tifffile.imwrite(tmp_path / "z.tif", heights_mm)
    scene = read_scene(tmp_path / "z.tif", ReadOptions(camera=TelecentricCamera(1, 1, 0.001)))
    np.testing.assert_allclose(scene.depth, [[0.03, 0.02], [0.01, 0.0]], atol=1e-7)
    assert not scene.valid[1, 1] and scene.T_world_camera[2, 3] == pytest.approx(0.04)


def test_png_header_claiming_a_huge_image_is_refused_before_decoding(tmp_path):
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", 100_000, 100_000, 16, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    (tmp_path / "huge.png").write_bytes(b"\x89PNG\r\n\x1a\n" + chunk)
    with pytest.raises(SceneFormatError, match="10,000,000,000 pixels"):
        read_scene(tmp_path / "huge.png", ReadOptions(camera=CORNELL_CAMERA, depth_scale_m=0.001))


def test_tiff_header_claiming_a_huge_image_is_refused_before_decoding(tmp_path):
    import tracemalloc

    tifffile.imwrite(tmp_path / "huge.tiff", np.zeros((2, 2), dtype=np.float32))
    raw = bytearray((tmp_path / "huge.tiff").read_bytes())
    with tifffile.TiffFile(tmp_path / "huge.tiff") as tif:
        tags = tif.pages[0].tags  # type: ignore[union-attr]
        for code in (256, 257):  # ImageWidth, ImageLength
            tag = tags[code]
            raw[tag.valueoffset : tag.valueoffset + tag.count * (2 if tag.dtype == 3 else 4)] = (60000).to_bytes(
                2 if tag.dtype == 3 else 4, "little"
            )
    (tmp_path / "huge.tiff").write_bytes(bytes(raw))
    tracemalloc.start()
    try:
        with pytest.raises(SceneFormatError, match=r"huge\.tiff: header claims 3,600,000,000 pixels"):
            read_scene(tmp_path / "huge.tiff", ReadOptions(camera=CORNELL_CAMERA))
        assert tracemalloc.get_traced_memory()[1] < 50 * 2**20
    finally:
        tracemalloc.stop()


def test_find_scenes_follows_a_symlink_loop_only_once(tmp_path):
    write_point_map_tiff(tmp_path / "scenes" / "a.tiff", fixed_scene())
    (tmp_path / "scenes" / "sub").mkdir()
    (tmp_path / "scenes" / "sub" / "up").symlink_to("..")
    (tmp_path / "scenes" / "again").symlink_to(tmp_path / "scenes" / "sub")
    assert find_scenes(tmp_path / "scenes") == [tmp_path / "scenes" / "a.tiff"]
