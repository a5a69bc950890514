"""The ground-truth sidecar of a synthetic scene: ``<stem>.gt.json`` plus the part mesh beside it.

Layout (JSON, metres, row-major 4x4 matrices, camera frame = the depth image's, OpenCV axes)::

    {
      "format": "binpick-synthetic-ground-truth", "version": 1,
      "scene": "<stem>.tif",                        # the scene file it belongs to (same folder)
      "part": {"name": "tee", "mesh": "tee.gt.ply", "mesh_sha256": "...", "wide": false,
               "source": "procedural", "units": "m"},
      "instances": [{"T_camera_object": [[...], ...]}, ...],   # one per part in the bin
      "T_world_camera": [[...], ...],               # world = bin frame (z up, gravity -z)
      "bin": {BinConfig fields} or null,            # the bin, in the world frame
      "camera": {StereoCameraConfig fields},        # left = the depth image's pinhole camera
      "heap": {HeapConfig fields, "dropped": n, "sim_time_s": t, "at_rest": true},
      "view": {ViewConfig fields}, "seed": [base seed, scene index],
      "artefacts": {"no_surface": px, "stereo_shadow": px, ...}
    }

Scene readers skip every file with ``.gt.`` in its name (``*.gt.json``, ``*.gt.ply``): they are not
scenes. Several scenes of one part share one mesh file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from sim.bin import BinConfig
from sim.camera import StereoCameraConfig
from store.errors import SceneFormatError
from store.jsonio import read_json
from store.synthetic import GROUND_TRUTH_SUFFIX, ground_truth_path
from store.write import atomic_paths

FORMAT = "binpick-synthetic-ground-truth"
VERSION = 1
GT_SUFFIX = GROUND_TRUTH_SUFFIX  # the sidecar's name is store.synthetic's rule


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Everything known about a synthetic scene that the depth image does not say.

    mesh: the part in its object frame (metres); T_camera_object: (N, 4, 4) float64 instance poses;
    T_world_camera: (4, 4); part: the sidecar's ``part`` entry; extra: the other entries (heap,
    view, seed, artefacts) as written.
    """

    mesh: trimesh.Trimesh
    T_camera_object: np.ndarray
    T_world_camera: np.ndarray
    bin: BinConfig | None
    camera: StereoCameraConfig
    part: dict[str, Any]
    scene_file: str
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def count(self) -> int:
        return len(self.T_camera_object)

    @property
    def up_camera(self) -> np.ndarray:
        """(3,) unit world "up" (against gravity) in the camera frame."""
        return self.T_world_camera[2, :3].copy()

    def bin_mesh_camera(self) -> trimesh.Trimesh | None:
        """The bin and its table in the camera frame (None for a scene without a bin)."""
        if self.bin is None:
            return None
        return self.bin.mesh().apply_transform(np.linalg.inv(self.T_world_camera))

    def to_json(self, mesh_file: str) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "scene": self.scene_file,
            "part": {**self.part, "mesh": mesh_file},
            "instances": [{"T_camera_object": T.tolist()} for T in self.T_camera_object],
            "T_world_camera": self.T_world_camera.tolist(),
            "bin": None if self.bin is None else self.bin.to_dict(),
            "camera": self.camera.to_dict(),
            **self.extra,
        }


def gt_path_for(scene_path: Path) -> Path:
    """``dir/stem.tif`` -> ``dir/stem.gt.json`` (:func:`store.synthetic.ground_truth_path`)."""
    return ground_truth_path(scene_path)


def write_ground_truth(path: Path, gt: GroundTruth) -> Path:
    """Write ``path`` (``*.gt.json``) and, unless an identical one is there, the part mesh as
    ``<part>.gt.ply`` (binary PLY, vertices as built) beside it. Returns the JSON path."""
    mesh_file = f"{gt.part['name']}.gt.ply"
    mesh_path = path.with_name(mesh_file)
    blob = gt.mesh.export(file_type="ply", encoding="binary")
    assert isinstance(blob, bytes)
    # unique temporary names: worker processes writing scenes of one part share the mesh file
    if not (mesh_path.exists() and mesh_path.read_bytes() == blob):
        with atomic_paths([mesh_path]) as (temp,):
            temp.write_bytes(blob)
    with atomic_paths([path]) as (temp,):
        temp.write_text(json.dumps(gt.to_json(mesh_file), indent=1))
    return path


def read_ground_truth(path: Path | str) -> GroundTruth:
    """Read a ``*.gt.json`` sidecar (and its mesh); a scene path ``stem.tif`` finds its sidecar."""
    path = Path(path)
    if not path.name.endswith(GT_SUFFIX):
        path = gt_path_for(path)
    data = read_json(
        path, "ground truth", SceneFormatError, missing=f"{path}: no ground-truth sidecar (is this a synthetic scene?)"
    )
    if data.get("format") != FORMAT or data.get("version") != VERSION:
        raise SceneFormatError(f"{path}: not a binpick ground-truth file of version {VERSION}")
    try:
        mesh_path = path.with_name(data["part"]["mesh"])
        mesh = trimesh.load(mesh_path, force="mesh", process=False)
        if not isinstance(mesh, trimesh.Trimesh):
            raise SceneFormatError(f"{mesh_path}: not a triangle mesh")
        poses = np.array([i["T_camera_object"] for i in data["instances"]], dtype=np.float64).reshape(-1, 4, 4)
        known = {"format", "version", "scene", "part", "instances", "T_world_camera", "bin", "camera"}
        return GroundTruth(
            mesh=mesh,
            T_camera_object=poses,
            T_world_camera=np.array(data["T_world_camera"], dtype=np.float64),
            bin=None if data["bin"] is None else BinConfig.from_dict(data["bin"]),
            camera=StereoCameraConfig.from_dict(data["camera"]),
            part=dict(data["part"]),
            scene_file=str(data["scene"]),
            extra={k: v for k, v in data.items() if k not in known},
        )
    except (KeyError, TypeError, ValueError) as error:
        raise SceneFormatError(f"{path}: ground truth is incomplete or malformed ({error})") from None
