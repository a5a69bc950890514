"""Scene writers for the formats no real sample exists for here (and for ``sim/``).

Every writer is atomic: all files of a scene (the image and its sidecars) are written to
temporary files in the target folder first and renamed into place only when all of them are
complete, so an error leaves nothing half-written. :func:`atomic_paths` / :func:`atomic_file` and
:func:`atomic_folder` are the project's one way to write a file or a folder atomically (every
writer in every layer uses them). Reading what a writer wrote gives back the
same Scene: validity, camera and ``T_world_camera`` exactly; depth and points exactly for every
scene a reader returned (read -> write -> read is the identity). Formats in millimetres cannot
hold every float32 metre value (about 2 % of them fall between two float32 millimetre values), so an
arbitrary float32 depth comes back within one float32 ulp; :func:`snap_to_file_grid` moves depth
or points onto the representable values first, for scenes made in memory (``sim/``). Depth PNGs
hold multiples of their depth scale.

- :func:`write_point_map_tiff`: ``<stem>.tiff`` float32 (H, W, 3) XYZ millimetres, NaN where
  invalid, camera frame; ``<stem>_calib.json`` an Ensenso-layout camera node (column-major
  matrices, ``Sensor/Size``; identity ``Link``; ``binpick.T_world_camera``); ``<stem>_left.png``
  the intensity image, if any.
- :func:`write_telecentric_tiff`: float32 z (H, W) or xyz (H, W, 3) millimetres, NaN where
  invalid; ``<stem>.json`` with the telecentric camera, ``depth_scale_m`` 0.001, the pose.
- :func:`write_depth_png`: uint16 counts of ``depth_scale_m``, 0 where invalid; ``<stem>.json``
  with the pinhole or telecentric camera, ``depth_scale_m``, the pose.
- :func:`write_ply`: binary little-endian PLY of the valid points (x y z float32 metres, camera
  frame; red green blue if there is intensity); ``<stem>.json`` with the camera and the pose, so
  the reader projects the points back onto the same pixels.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import tifffile

from store.camera import PinholeCamera, TelecentricCamera
from store.errors import ConfigError
from store.readers import common, ensenso_json
from store.scene import Scene

FORMAT_VERSION = 1


def snap_to_file_grid(values_m: np.ndarray, unit_m: float = 0.001) -> np.ndarray:
    """float32 metres -> the nearest values a float32 file in ``unit_m`` units reads back exactly.

    values_m: any shape, float32 metres (NaN kept). For depth or a point map about to be written
    as a point-map TIFF or telecentric render (millimetres), so the written Scene equals the read one.
    """
    return common.to_metres(common.from_metres(np.asarray(values_m, dtype=np.float32), unit_m), unit_m)


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current


def _fsync(path: Path) -> None:
    """Flush a file's (or a folder's entries') content to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_paths(paths: list[Path]) -> Iterator[list[Path]]:
    """The one atomic file writer: yield temporary paths beside ``paths`` (folders made as needed,
    names ``.<name>.<random>.tmp``); on success fsync each, rename them all into place with an
    ordinary new file's mode and fsync their folders; on any error remove them, leaving nothing behind."""
    temps: list[Path] = []
    try:
        for path in paths:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            os.close(fd)
            temps.append(Path(name))
        yield temps
        mode = 0o666 & ~_umask()
        for temp in temps:
            os.chmod(temp, mode)  # mkstemp makes 0600 files; written files get the usual mode
            _fsync(temp)
        for temp, path in zip(temps, paths, strict=True):
            os.replace(temp, path)
        for folder in {path.parent for path in paths}:
            _fsync(folder)
    finally:
        for temp in temps:
            temp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_file(path: Path) -> Iterator[Path]:
    """:func:`atomic_paths` for one file: yield its temporary path, renamed to ``path`` on success."""
    with atomic_paths([Path(path)]) as (temp,):
        yield temp


@contextlib.contextmanager
def atomic_folder(out: Path) -> Iterator[Path]:
    """The one atomic folder writer: yield an empty temporary folder beside ``out`` (``.<name>.<random>.partial``);
    on success fsync every file in it and rename it to ``out`` (which must be absent or an empty
    folder); on any error remove it, so ``out`` appears only when complete."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        yield work
        os.chmod(work, 0o777 & ~_umask())  # mkdtemp makes 0700 folders
        for path in sorted(work.rglob("*"), reverse=True):  # files before the folders holding them
            _fsync(path)
        _fsync(work)
        if out.exists():
            out.rmdir()  # empty (callers check before writing)
        work.replace(out)
        _fsync(out.parent)
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)


def _write_all(files: dict[Path, Callable[[Path], None]]) -> None:
    with atomic_paths(list(files)) as temps:
        for temp, write in zip(temps, files.values(), strict=True):
            write(temp)


def _json_writer(data: dict[str, Any]) -> Callable[[Path], None]:
    def write(temp: Path) -> None:
        temp.write_text(json.dumps(data, indent=2) + "\n")

    return write


def _png_writer(image: np.ndarray) -> Callable[[Path], None]:
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)

    def write(temp: Path) -> None:
        ok, encoded = cv2.imencode(".png", image)
        if not ok:
            raise ConfigError(f"{temp}: OpenCV could not encode the image as PNG")
        temp.write_bytes(encoded.tobytes())

    return write


def _tiff_writer(array: np.ndarray, compress: bool) -> Callable[[Path], None]:
    def write(temp: Path) -> None:
        photometric = "rgb" if array.ndim == 3 else "minisblack"
        tifffile.imwrite(temp, array, photometric=photometric, compression="zlib" if compress else None)

    return write


def _camera_frame_points_mm(scene: Scene) -> np.ndarray:
    points = scene.point_map().astype(np.float32, copy=True)
    points[~scene.valid] = np.nan
    return common.from_metres(points, 0.001)


def _pose_list(scene: Scene) -> list[list[float]]:
    return np.asarray(scene.T_world_camera, dtype=np.float64).tolist()


def _camera_sidecar(scene: Scene, **extra: Any) -> dict[str, Any]:
    return {"binpick_format": FORMAT_VERSION, **scene.camera.to_dict(), **extra, "T_world_camera": _pose_list(scene)}


def _stem_path(path: Path, suffix: str) -> Path:
    return path.with_name(f"{path.stem}{suffix}")


def ensenso_camera_node(camera: PinholeCamera, T_world_camera: np.ndarray) -> dict[str, Any]:
    """An Ensenso-layout camera JSON for a rectified pinhole camera (column-major matrices)."""
    K = ensenso_json.column_major(camera.K)
    return {
        "Calibration": {
            "Monocular": {"Left": {"Camera": K, "Distortion": [0.0, 0.0, 0.0, 0.0, 0.0]}},
            "Stereo": {"Left": {"Camera": K, "Rotation": ensenso_json.column_major(np.eye(3))}},
        },
        "Link": ensenso_json.matrix_to_link(np.eye(4), ""),
        "Sensor": {"Size": [camera.width, camera.height]},
        "binpick": {
            "format_version": FORMAT_VERSION,
            "point_map_frame": "camera",
            "T_world_camera": np.asarray(T_world_camera, dtype=np.float64).tolist(),
        },
    }


def write_point_map_tiff(path: Path, scene: Scene, compress: bool = False) -> list[Path]:
    """Write ``scene`` as an Ensenso point-map TIFF with its camera JSON (and left image).

    path: the ``.tif``/``.tiff`` to write; the scene's camera must be pinhole. compress: zlib
    (smaller, slower to read). Returns the paths written.
    """
    path = Path(path)
    if not isinstance(scene.camera, PinholeCamera):
        raise ConfigError(f"{path}: a point-map TIFF needs a pinhole camera; use write_telecentric_tiff")
    files: dict[Path, Callable[[Path], None]] = {
        path: _tiff_writer(_camera_frame_points_mm(scene), compress),
        _stem_path(path, "_calib.json"): _json_writer(ensenso_camera_node(scene.camera, scene.T_world_camera)),
    }
    if scene.intensity is not None:
        files[_stem_path(path, "_left.png")] = _png_writer(scene.intensity)
    _write_all(files)
    return list(files)


def write_telecentric_tiff(
    path: Path, scene: Scene, channels: Literal["z", "xyz"] = "z", compress: bool = False
) -> list[Path]:
    """Write a telecentric render: z (H, W) or xyz (H, W, 3) float32 mm + ``<stem>.json``."""
    path = Path(path)
    if not isinstance(scene.camera, TelecentricCamera):
        raise ConfigError(f"{path}: a telecentric render needs a telecentric camera; use write_point_map_tiff")
    if channels == "xyz":
        array = _camera_frame_points_mm(scene)
    elif channels == "z":
        depth = np.where(scene.valid, scene.depth, np.float32(np.nan)).astype(np.float32)
        array = common.from_metres(depth, 0.001)
    else:
        raise ConfigError(f"channels: expected 'z' or 'xyz', got {channels!r}")
    files = {
        path: _tiff_writer(array, compress),
        path.with_suffix(".json"): _json_writer(_camera_sidecar(scene, depth_scale_m=0.001)),
    }
    _write_all(files)
    return list(files)


def write_depth_png(path: Path, scene: Scene, depth_scale_m: float) -> list[Path]:
    """Write a 16-bit depth PNG (counts of ``depth_scale_m`` metres; 0 = invalid) + ``<stem>.json``."""
    path = Path(path)
    if not (np.isfinite(depth_scale_m) and depth_scale_m > 0):
        raise ConfigError(f"depth_scale_m: must be a positive finite number, got {depth_scale_m!r}")
    counts = np.rint(scene.depth.astype(np.float64) / depth_scale_m)
    counts[~scene.valid] = 0
    valid_counts = counts[scene.valid]
    if valid_counts.size and (valid_counts.max() > 65535 or valid_counts.min() < 1):
        raise ConfigError(
            f"{path}: depths {scene.depth[scene.valid].min():.4g}..{scene.depth[scene.valid].max():.4g} m do not "
            f"fit 16 bits at depth_scale_m={depth_scale_m} (1..65535 counts)"
        )
    files = {
        path: _png_writer(counts.astype(np.uint16)),
        path.with_suffix(".json"): _json_writer(_camera_sidecar(scene, depth_scale_m=float(depth_scale_m))),
    }
    _write_all(files)
    return list(files)


def write_ply(path: Path, scene: Scene) -> list[Path]:
    """Write the valid points as binary PLY (metres, camera frame) + ``<stem>.json`` (camera, pose)."""
    path = Path(path)
    points = scene.point_map()[scene.valid].astype("<f4")
    properties = ["property float x", "property float y", "property float z"]
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    colours = None
    if scene.intensity is not None:
        rgb = scene.intensity if scene.intensity.ndim == 3 else np.repeat(scene.intensity[..., None], 3, axis=2)
        colours = rgb[scene.valid]
        properties += ["property uchar red", "property uchar green", "property uchar blue"]
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(points), dtype=fields)
    vertices["x"], vertices["y"], vertices["z"] = points.T
    if colours is not None:
        vertices["red"], vertices["green"], vertices["blue"] = colours.T
    header = "\n".join(
        ["ply", "format binary_little_endian 1.0", "comment binpick units metres, camera frame",
         f"element vertex {len(points)}", *properties, "end_header"]
    )  # fmt: skip

    def write(temp: Path) -> None:
        with open(temp, "wb") as fh:
            fh.write(header.encode("ascii") + b"\n")
            fh.write(vertices.tobytes())

    files = {path: write, path.with_suffix(".json"): _json_writer(_camera_sidecar(scene))}
    _write_all(files)
    return list(files)
