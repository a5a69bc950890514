"""Ensenso file camera: the real N35 capture, several captures, both distortion layouts, bad files."""

from __future__ import annotations

import json
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from bench.matcher import PLATE, RIGHT_BIN, plane_rms_mm
from store.errors import SceneFormatError
from store.read import ReadOptions, find_scenes, read_scene, read_scenes
from store.readers import ensenso
from store.scene import Scene
from tests.conftest import ENSENSO_ZIP, require_real

BASE = "13126031178767_150457"
pytestmark = pytest.mark.real_data


@pytest.fixture(scope="module")
def members() -> dict[str, bytes]:
    with zipfile.ZipFile(require_real(ENSENSO_ZIP)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


@pytest.fixture(scope="module")
def scene() -> Scene:
    return read_scene(require_real(ENSENSO_ZIP))


def write_zip(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return path


def plate_points(scene: Scene) -> np.ndarray:
    return scene.point_map()[PLATE][scene.valid[PLATE]].astype(np.float64)


def test_real_capture_is_1280x1024_pinhole_with_plausible_depth(scene):
    assert (scene.width, scene.height) == (1280, 1024)
    assert scene.camera.model == "pinhole"
    assert scene.valid_fraction >= 0.15
    assert 0.45 <= float(np.median(scene.depth[scene.valid])) <= 0.65
    assert scene.source.format == "ensenso-filecamera" and scene.source.capture is None
    assert scene.intensity is not None and scene.intensity.shape == (1024, 1280)
    np.testing.assert_array_equal(scene.T_world_camera, np.eye(4))


def test_calibration_plate_is_a_plane_at_half_a_metre(scene):
    points = plate_points(scene)
    assert len(points) > 0.5 * 340 * 350
    assert plane_rms_mm(points) <= 0.6
    assert 0.50 <= np.median(points[:, 2]) <= 0.51


def test_depth_covers_both_bins(scene):
    """Issue 17: padding and the JSON's matcher settings give depth across the whole image."""
    assert scene.valid_fraction >= 0.38
    assert scene.valid.any(axis=0).mean() >= 0.97
    assert scene.valid[RIGHT_BIN].mean() >= 0.40


def test_depth_is_zero_exactly_where_invalid_and_points_agree(scene):
    assert (scene.depth[~scene.valid] == 0).all() and (scene.depth[scene.valid] > 0).all()
    np.testing.assert_allclose(scene.point_map()[scene.valid][:, 2], scene.depth[scene.valid])


def test_folder_and_enscam_give_the_same_scene(scene, members, tmp_path):
    folder = tmp_path / "camera"
    folder.mkdir()
    for name, data in members.items():
        (folder / name).write_bytes(data)
    enscam = shutil.copy(ENSENSO_ZIP, tmp_path / "capture.enscam")
    for other in (read_scene(folder), read_scene(enscam)):
        assert other.source.content_hash == scene.source.content_hash
        np.testing.assert_array_equal(other.depth, scene.depth)
    assert find_scenes(tmp_path) == [folder, Path(enscam)]


def test_several_captures_in_one_archive_each_become_a_scene(members, tmp_path):
    second = "13126031200000_150457"
    files = dict(members)
    files.update({name.replace(BASE, second): data for name, data in members.items()})
    path = write_zip(tmp_path / "two.zip", files)
    scenes = read_scenes(path)
    assert [s.source.capture for s in scenes] == [BASE, second]
    assert read_scene(path, ReadOptions(capture=second)).source.capture == second
    assert read_scene(path, ReadOptions(capture=1)).source.capture == second
    with pytest.raises(SceneFormatError, match="no capture named 'nope'"):
        read_scenes(path, ReadOptions(capture="nope"))


def test_newer_distortion_dict_layout_gives_the_same_depth(scene, members, tmp_path):
    node = json.loads(members[f"{BASE}_calib.json"])
    for side in ("Left", "Right"):
        k1, k2, p1, p2, k3 = node["Calibration"]["Monocular"][side]["Distortion"]
        node["Calibration"]["Monocular"][side]["Distortion"] = {
            "K1": k1, "K2": k2, "K3": k3, "T1": p1, "T2": p2, "Rx": 1e-3, "Ry": -1e-3,
        }  # fmt: skip
    files = dict(members) | {f"{BASE}_calib.json": json.dumps(node).encode()}
    other = read_scene(write_zip(tmp_path / "new.zip", files))
    np.testing.assert_array_equal(other.depth, scene.depth)


def test_apply_link_sets_the_world_pose_from_the_link(members, tmp_path):
    node = json.loads(members[f"{BASE}_calib.json"])
    linked = read_scene(ENSENSO_ZIP, ReadOptions(apply_link=True))
    R, t = linked.T_world_camera[:3, :3], linked.T_world_camera[:3, 3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t * 1000, node["Link"]["Translation"])
    axis = np.array(node["Link"]["Rotation"]["Axis"])
    np.testing.assert_allclose(R @ axis, axis, atol=1e-9)  # the axis is the rotation's fixed direction
    np.testing.assert_allclose(np.arccos((np.trace(R) - 1) / 2), node["Link"]["Rotation"]["Angle"], atol=1e-9)


def test_rectification_maps_are_cached_per_calibration(members):
    node = json.loads(members[f"{BASE}_calib.json"])
    calib = ensenso.parse_calibration(node, "test")
    assert ensenso.rectification_maps(calib) is ensenso.rectification_maps(ensenso.parse_calibration(node, "again"))


@pytest.mark.parametrize(
    "key",
    ["Calibration/Stereo/Reprojection", "Calibration/Monocular/Right/Distortion", "Sensor/Size",
     "Parameters/DisparityMap/StereoMatching/NumberOfDisparities"],
)  # fmt: skip
def test_calibration_with_a_key_missing_names_the_key(members, tmp_path, key):
    node = json.loads(members[f"{BASE}_calib.json"])
    parent = node
    *path, last = key.split("/")
    for part in path:
        parent = parent[part]
    del parent[last]
    files = dict(members) | {f"{BASE}_calib.json": json.dumps(node).encode()}
    with pytest.raises(SceneFormatError, match=f"missing the key {key}"):
        read_scene(write_zip(tmp_path / "bad.zip", files))


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("Parameters/DisparityMap/StereoMatching/NumberOfDisparities", 1e12, "must be in 1..1280"),
        ("Parameters/DisparityMap/StereoMatching/MinimumDisparity", -1e12, "must be within +-1280"),
        ("Parameters/DisparityMap/PostProcessing/UniquenessRatio", 1e12, "must be in 0..100"),
        ("Parameters/DisparityMap/PostProcessing/SpeckleRemoval/RegionSize", -5, "must be in 0..1e+06"),
        ("Parameters/DisparityMap/Scaling", 1.0, "needs 4.5 GiB"),
    ],
)
def test_calibration_values_that_would_overflow_or_exhaust_the_matcher_are_refused(
    members, tmp_path, key, value, message
):
    node = json.loads(members[f"{BASE}_calib.json"])
    parent = node
    *path, last = key.split("/")
    for part in path:
        parent = parent[part]
    parent[last] = value
    if key.endswith("Scaling"):  # full resolution over 1,024 disparities: (1280 + 1024) x 1024 x 1024 int16 costs
        node["Parameters"]["DisparityMap"]["StereoMatching"]["NumberOfDisparities"] = 1024
    files = dict(members) | {f"{BASE}_calib.json": json.dumps(node).encode()}
    with pytest.raises(
        SceneFormatError, match=re.escape(f"{key} " if not key.endswith("Scaling") else "") + ".*" + re.escape(message)
    ):
        read_scene(write_zip(tmp_path / "bad.zip", files))


def test_a_sensor_size_of_billions_of_pixels_is_refused_before_allocating(members, tmp_path):
    node = json.loads(members[f"{BASE}_calib.json"])
    node["Sensor"]["Size"] = [60000, 60000]
    node["Parameters"]["DisparityMap"]["StereoMatching"]["NumberOfDisparities"] = 16
    files = dict(members) | {f"{BASE}_calib.json": json.dumps(node).encode()}
    with pytest.raises(SceneFormatError, match="header claims 3,600,000,000 pixels"):
        read_scene(write_zip(tmp_path / "huge.zip", files))


def test_truncated_archive_is_reported(tmp_path):
    data = require_real(ENSENSO_ZIP).read_bytes()
    path = tmp_path / "cut.zip"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SceneFormatError, match=r"cut\.zip"):
        read_scene(path)


def test_corrupt_member_is_reported(members, tmp_path):
    path = write_zip(tmp_path / "ok.zip", members)
    raw = bytearray(path.read_bytes())
    start = raw.find(members[f"{BASE}_left.png"][100:140])
    raw[start : start + 2000] = bytes(2000)
    path.write_bytes(bytes(raw))
    with pytest.raises(SceneFormatError, match=r"ok\.zip"):
        read_scene(path)


def test_corrupt_deflated_member_is_reported_not_a_zlib_traceback(members, tmp_path):
    path = tmp_path / "deflated.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(f"{BASE}_left.png")
    raw = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + 100  # inside the deflate stream
    raw[start : start + info.compress_size // 2 : 97] = bytes(len(raw[start : start + info.compress_size // 2 : 97]))
    path.write_bytes(bytes(raw))
    with pytest.raises(SceneFormatError, match=rf"deflated\.zip: member {BASE}_left\.png is truncated or corrupt"):
        read_scene(path)


def test_archive_without_a_capture_is_reported(tmp_path):
    path = write_zip(tmp_path / "other.zip", {"readme.txt": b"hello"})
    with pytest.raises(SceneFormatError, match="no Ensenso capture"):
        read_scene(path)


def test_archive_with_only_a_left_image_says_a_stereo_pair_is_needed(members, tmp_path):
    files = {k: v for k, v in members.items() if not k.endswith("_right.png")}
    with pytest.raises(SceneFormatError, match="needs a stereo pair"):
        read_scene(write_zip(tmp_path / "mono.zip", files))


def test_image_of_the_wrong_size_is_refused_before_decoding(members, tmp_path):
    import cv2

    _, small = cv2.imencode(".png", np.zeros((10, 12), dtype=np.uint8))
    files = dict(members) | {f"{BASE}_right.png": small.tobytes()}
    with pytest.raises(SceneFormatError, match="is 12x10, the camera JSON says 1280x1024"):
        read_scene(write_zip(tmp_path / "small.zip", files))
