"""PCD and PLY: the shared real clouds, hand-written ascii/binary files, headers that lie."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from store.camera import PinholeCamera, TelecentricCamera
from store.errors import SceneFormatError
from store.open3d_import import open3d
from store.read import ReadOptions, read_scene
from tests.conftest import PCD_ORGANIZED, PCD_UNORGANIZED, require_real

CAMERA = PinholeCamera(640, 480, 600.0, 600.0, 319.5, 239.5)


def pcd_text(points: np.ndarray, width: int, height: int, data: str = "ascii", claimed: int | None = None) -> bytes:
    header = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {claimed or len(points)}\nDATA {data}\n"
    )
    if data == "ascii":
        body = "".join(" ".join(f"{v:.9g}" for v in p) + "\n" for p in points).encode()
    else:
        body = points.astype("<f4").tobytes()
    return header.encode() + body


def grid_points(h: int = 4, w: int = 5) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = 0.5 + 0.01 * u
    pts = np.stack([(u - 2.0) / 100.0 * z, (v - 1.5) / 100.0 * z, z], axis=-1).reshape(-1, 3).astype(np.float32)
    pts[3] = np.nan
    return pts


@pytest.mark.real_data
def test_organized_real_pcd_keeps_its_grid_and_nan_holes_in_place():
    path = require_real(PCD_ORGANIZED)
    scene = read_scene(path)
    assert (scene.width, scene.height) == (640, 480)
    raw = open3d().t.io.read_point_cloud(str(path), remove_nan_points=False).point.positions.numpy()
    holes = np.isnan(raw).any(axis=1).reshape(480, 640)
    assert 0.2 < holes.mean() < 0.5
    np.testing.assert_array_equal(~scene.valid, holes)
    np.testing.assert_array_equal(scene.depth[scene.valid], raw.reshape(480, 640, 3)[..., 2][scene.valid])
    assert scene.camera.model == "pinhole" and scene.intensity is not None and scene.intensity.shape == (480, 640, 3)


@pytest.mark.real_data
def test_unorganized_real_pcd_is_projected_through_the_given_camera():
    scene = read_scene(require_real(PCD_UNORGANIZED), ReadOptions(camera=CAMERA))
    assert scene.camera == CAMERA and scene.source.format == "pcd"
    assert 5000 < scene.valid.sum() <= 30149
    assert 0.45 < float(np.median(scene.depth[scene.valid])) < 0.52


@pytest.mark.real_data
def test_unorganized_real_pcd_through_a_fitted_telecentric_view():
    options = ReadOptions(camera=TelecentricCamera(1, 1, 0.001), fit_view=True)
    scene = read_scene(require_real(PCD_UNORGANIZED), options)
    assert scene.camera.model == "telecentric" and 100 < scene.width < 130 and 90 < scene.height < 110


@pytest.mark.real_data
def test_unorganized_cloud_without_a_camera_says_which_flags_to_give():
    with pytest.raises(SceneFormatError, match="--fx --fy --cx --cy"):
        read_scene(require_real(PCD_UNORGANIZED))


@pytest.mark.real_data
def test_truncated_compressed_pcd_is_reported(tmp_path):
    data = require_real(PCD_ORGANIZED).read_bytes()
    path = tmp_path / "cut.pcd"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SceneFormatError, match="header promises 307,200 points"):
        read_scene(path)


@pytest.mark.parametrize("data", ["ascii", "binary"])
def test_hand_written_organized_pcd_round_trips_points(tmp_path, data):
    pts = grid_points()
    path = tmp_path / "grid.pcd"
    path.write_bytes(pcd_text(pts, 5, 4, data))
    scene = read_scene(path)
    assert (scene.width, scene.height) == (5, 4) and not scene.valid[0, 3] and scene.valid.sum() == 19
    np.testing.assert_allclose(scene.camera.fx, 100.0, rtol=1e-4)
    np.testing.assert_array_equal(scene.points[scene.valid], pts.reshape(4, 5, 3)[scene.valid])


@pytest.mark.parametrize("data", ["ascii", "binary"])
def test_pcd_header_promising_more_points_than_the_file_holds(tmp_path, data):
    path = tmp_path / "short.pcd"
    path.write_bytes(pcd_text(grid_points(), 25, 1, data, claimed=25))
    with pytest.raises(SceneFormatError, match="header promises 25 points, the file holds 20"):
        read_scene(path, ReadOptions(camera=CAMERA))


def test_pcd_header_claiming_a_billion_points_fails_before_allocating(tmp_path):
    path = tmp_path / "huge.pcd"
    path.write_bytes(pcd_text(grid_points(), 1_000_000_000, 1, "binary", claimed=1_000_000_000))
    tracemalloc.start()
    with pytest.raises(SceneFormatError, match="1,000,000,000 points"):
        read_scene(path, ReadOptions(camera=CAMERA))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 10 * 2**20


def ply_bytes(points: np.ndarray, claimed: int | None = None, ascii: bool = False, unit: str | None = None) -> bytes:
    header = ["ply", f"format {'ascii' if ascii else 'binary_little_endian'} 1.0"]
    header += [f"comment units {unit}"] if unit else []
    header += [f"element vertex {claimed or len(points)}", "property float x", "property float y",
               "property float z", "end_header"]  # fmt: skip
    if ascii:
        body = "".join(" ".join(f"{v:.9g}" for v in p) + "\n" for p in points).encode()
    else:
        body = points.astype("<f4").tobytes()
    return ("\n".join(header) + "\n").encode() + body


def test_ply_in_millimetres_is_read_in_metres(tmp_path):
    pts = grid_points()[np.r_[0:3, 4:20]]
    (tmp_path / "mm.ply").write_bytes(ply_bytes(pts * 1000, ascii=True))
    (tmp_path / "m.ply").write_bytes(ply_bytes(pts, unit="metres"))
    camera = PinholeCamera(5, 4, 100.0, 100.0, 2.0, 1.5)
    mm, m = (read_scene(tmp_path / name, ReadOptions(camera=camera)) for name in ("mm.ply", "m.ply"))
    np.testing.assert_allclose(mm.depth, m.depth, rtol=1e-6)
    assert m.valid.sum() == 19 and not m.valid[0, 3]


def test_ascii_ply_with_colours_and_faces_reads_the_vertices_as_the_binary_one(tmp_path):
    pts = grid_points()[np.r_[0:3, 4:20]]
    rgb = np.arange(len(pts) * 3).reshape(-1, 3) % 256
    header = [
        "ply", "format ascii 1.0", "comment units metres", f"element vertex {len(pts)}",
        "property float x", "property float y", "property float z",
        "property uchar red", "property uchar green", "property uchar blue",
        "element face 1", "property list uchar int vertex_indices", "end_header",
    ]  # fmt: skip
    rows = [
        " ".join([*(repr(float(v)) for v in p), *(str(int(c)) for c in col)]) for p, col in zip(pts, rgb, strict=True)
    ]
    (tmp_path / "a.ply").write_text("\n".join(header + rows + ["3 0 1 2", ""]))
    (tmp_path / "m.ply").write_bytes(ply_bytes(pts, unit="metres"))
    camera = PinholeCamera(5, 4, 100.0, 100.0, 2.0, 1.5)
    a, m = (read_scene(tmp_path / name, ReadOptions(camera=camera)) for name in ("a.ply", "m.ply"))
    np.testing.assert_array_equal(a.depth, m.depth)
    np.testing.assert_array_equal(a.valid, m.valid)
    assert a.intensity is not None and a.intensity[a.valid].tolist() == rgb.tolist()


@pytest.mark.parametrize("ascii", [True, False])
def test_ply_header_promising_more_points_than_the_file_holds(tmp_path, ascii):
    path = tmp_path / "short.ply"
    path.write_bytes(ply_bytes(grid_points(), claimed=21, ascii=ascii))
    with pytest.raises(SceneFormatError, match="header promises 21 points, the file holds 20"):
        read_scene(path, ReadOptions(camera=CAMERA))


def test_ply_header_claiming_a_billion_points_fails_before_allocating(tmp_path):
    path = tmp_path / "huge.ply"
    path.write_bytes(ply_bytes(grid_points(), claimed=1_000_000_000))
    with pytest.raises(SceneFormatError, match="1,000,000,000 points"):
        read_scene(path, ReadOptions(camera=CAMERA))


def test_garbage_with_a_pcd_extension_is_reported(tmp_path):
    path = tmp_path / "noise.pcd"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(SceneFormatError, match=r"noise\.pcd"):
        read_scene(path)


def test_projection_keeps_the_nearest_point_per_pixel(tmp_path):
    pts = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.5], [0.0, 0.0, 2.0], [0.01, 0.0, 1.0]], dtype=np.float32)
    path = tmp_path / "stack.ply"
    path.write_bytes(ply_bytes(pts, unit="metres"))
    scene = read_scene(path, ReadOptions(camera=PinholeCamera(3, 1, 100.0, 100.0, 1.0, 0.0)))
    np.testing.assert_array_equal(scene.depth, [[0.0, 0.5, 1.0]])
