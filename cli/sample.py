"""``binpick sample PATH [--json] [--preview OUT.png] [--gripper FILE] [--save OUT.npz]``.

Samples antipodal grasp candidates on one scene (any format ``store.read`` knows; the scene
flags of :mod:`cli.scene_args` apply) and prints how many were found and how long it took.

- ``--gripper FILE`` (TOML / JSON, default ``model/grippers/default.toml``) and single-field
  overrides ``--opening-max-m 0.05``, ``--mu 0.4``, ...
- Sampler flags (:class:`model.sampling.SamplerConfig`): ``--edge-low-m``, ``--edge-high-m``,
  ``--holes far|ignore``, ``--depth-max-m``, ``--max-candidates``, ``--seed``, ...
- Region of interest (contacts only inside): ``--roi-polygon "U,V U,V U,V ..."`` (pixels; several
  quoted polygons are their union) and/or
  ``--roi-box-min X Y Z --roi-box-max X Y Z`` (camera frame, metres).
- Real-depth guards (:mod:`model.guards`, on by default; ``--guards.no-enabled`` turns them off):
  the working depth range (estimated from the scene's support plane unless ``--depth-min-m`` and
  ``--depth-max-m`` give it), narrow candidates and strokes that leave the image plane dropped;
  ``--guards.max-height-m``, ``--guards.min-width-px``, ... tune them.
- ``--json``: one object ``{"path", "capture", "scene_id", "candidates", "seconds", "timings_ms",
  "on_valid_depth", "gripper", "sampler", "roi", "guards", "best"}``; ``best`` lists the first 10
  candidates (id hex, centre, angle, width, quality).
- ``--preview OUT.png``: the depth image (grey, near = bright, holes white) with the depth
  edges in black and every candidate as a blue closing line with its two jaws (the paper's
  Fig. 2); the region of interest in green.
- ``--save OUT.npz``: the candidates' arrays (``Candidates.arrays()``) plus ``scene_id`` and
  the sampler parameters as JSON.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Annotated, Any

import cv2
import numpy as np
import tyro

from cli.scene_args import SceneArgs
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.guards import GuardConfig, GuardReport, guard_line, guarded_sample
from model.sampling import (
    EdgeMap,
    RegionOfInterest,
    SamplerConfig,
    nearest_pixel,
)
from store.candidates import Candidates, id_to_hex
from store.errors import ConfigError
from store.outputs import Output, check_outputs, scene_inputs
from store.read import read_scene
from store.scene import Scene
from store.synthetic import heap_height_m
from store.write import atomic_paths

DEFAULT_GRIPPER = default_gripper_file()


@dataclass
class GripperOverrides:
    """Single gripper fields that replace the gripper file's values (metres; mu unitless)."""

    opening_min_m: float | None = None
    """Smallest opening (m)."""
    opening_max_m: float | None = None
    """Largest opening (m)."""
    finger_width_m: float | None = None
    """Finger extent along the jaw: the rectangle's d (m)."""
    finger_depth_m: float | None = None
    """How far the fingertips reach past the grasp centre (m)."""
    finger_thickness_m: float | None = None
    """Finger extent along the closing direction (m)."""
    palm_width_m: float | None = None
    """Palm extent along the closing direction (m)."""
    mu: float | None = None
    """Friction coefficient; the cone half-angle is atan(mu)."""
    approach_length_m: float | None = None
    """Length L of the approach vector (m)."""


@dataclass
class RoiArgs:
    """Region of interest: contacts only inside it."""

    roi_polygon: list[str] = field(default_factory=list)
    """Pixel polygons (their union), each one quoted string "U,V U,V U,V ..." of at least 3 vertices."""
    roi_box_min: tuple[float, float, float] | None = None
    """Corner X Y Z (camera frame, metres) of a box that contains the contacts."""
    roi_box_max: tuple[float, float, float] | None = None
    """Opposite corner X Y Z of the box."""

    def region(self) -> RegionOfInterest | None:
        if not self.roi_polygon and self.roi_box_min is None and self.roi_box_max is None:
            return None
        if (self.roi_box_min is None) != (self.roi_box_max is None):
            raise ConfigError("--roi-box-min and --roi-box-max go together")
        polygons = tuple(parse_polygon(text) for text in self.roi_polygon) or None
        return RegionOfInterest(polygons_uv=polygons, box_min_m=self.roi_box_min, box_max_m=self.roi_box_max)


def parse_polygon(text: str) -> tuple[tuple[float, float], ...]:
    """ "U,V U,V U,V ..." -> ((u, v), ...); :class:`ConfigError` naming the flag otherwise."""
    try:
        vertices = tuple((float(u), float(v)) for u, v in (pair.split(",") for pair in text.split()))
    except ValueError:
        raise ConfigError(f'--roi-polygon: expected "U,V U,V U,V ...", got {text!r}') from None
    if len(vertices) < 3 or not np.isfinite(vertices).all():
        raise ConfigError(f"--roi-polygon: need at least 3 finite vertices, got {text!r}")
    return vertices


@dataclass
class SampleArgs:
    """Sample antipodal grasp candidates on a scene."""

    path: tyro.conf.Positional[Path]
    """The scene file, Ensenso file camera (zip / folder) or depth image."""
    json: bool = False
    """Print one JSON object instead of a line of text."""
    preview: Path | None = None
    """Write the depth image with edges and candidates (PNG) here (a PNG already there is replaced)."""
    save: Path | None = None
    """Write the candidates (npz) here (an npz already there is replaced)."""
    gripper: Path = DEFAULT_GRIPPER
    """Gripper file (TOML or JSON)."""
    overrides: Annotated[GripperOverrides, tyro.conf.OmitArgPrefixes] = field(default_factory=GripperOverrides)
    sampler: Annotated[SamplerConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=SamplerConfig)
    roi: Annotated[RoiArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=RoiArgs)
    scene: Annotated[SceneArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneArgs)
    guards: GuardConfig = field(default_factory=GuardConfig)
    """Real-depth guards (model.guards): the working volume, narrow and tilted candidates."""


def on_valid_depth(scene: Scene, uv: np.ndarray) -> np.ndarray:
    """(...) bool: whether the pixels ``uv`` (..., 2), rounded, have valid depth."""
    return scene.valid[nearest_pixel(uv, scene.valid.shape)]


def summary(
    scene: Scene, candidates: Candidates, seconds: float, timings: dict[str, float], guards: GuardReport | None = None
) -> dict[str, Any]:
    n = len(candidates)
    best = [
        {
            "id": hex_id,
            "center_uv": [round(float(x), 2) for x in candidates.center_uv[k]],
            "center_m": [round(float(x), 5) for x in candidates.center_m[k]],
            "angle_rad": round(float(candidates.angle_rad[k]), 4),
            "width_m": round(float(candidates.width_m[k]), 5),
            "quality": round(float(candidates.quality[k]), 4),
        }
        for k, hex_id in enumerate(id_to_hex(candidates.ids[:10]))
    ]
    return {
        "path": str(scene.source.path),
        "capture": scene.source.capture,
        "scene_id": scene.scene_id,
        "candidates": n,
        "seconds": round(seconds, 4),
        "timings_ms": {k: round(v, 2) for k, v in timings.items()},
        "on_valid_depth": {
            "centers": float(on_valid_depth(scene, candidates.center_uv).mean()) if n else None,
            "contacts": float(on_valid_depth(scene, candidates.contacts_uv).mean()) if n else None,
        },
        "gripper": candidates.sampler["gripper"],
        "sampler": candidates.sampler["config"],
        "roi": candidates.sampler["roi"],
        "guards": guards.to_dict() if guards is not None else None,
        "best": best,
    }


def render_preview(
    scene: Scene, candidates: Candidates, edges: EdgeMap, roi: RegionOfInterest | None = None
) -> np.ndarray:
    """(H, W, 3) uint8 BGR: grey depth (near = bright, holes white), candidates blue (closing line
    and the two jaws), edges black on top, the region of interest outlined in green."""
    z = scene.depth[scene.valid]
    lo, hi = np.percentile(z, [1, 95]) if z.size else (0.0, 1.0)  # robust to far stereo outliers
    grey = np.clip((hi - scene.depth) / max(hi - lo, 1e-6) * 175 + 40, 40, 215).astype(np.uint8)
    grey[~scene.valid] = 255
    image = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    if roi is not None:
        outline = roi.mask(scene).astype(np.uint8)
        contours, _ = cv2.findContours(outline, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(image, contours, -1, (0, 170, 0), 2)
    if len(candidates):
        c = candidates.contacts_uv.astype(np.float64)
        e = c[:, 1] - c[:, 0]
        e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-9)
        p = np.stack([-e[:, 1], e[:, 0]], axis=1) * (candidates.finger_px[:, None] / 2)
        closing = np.round(c).astype(np.int32)
        jaws = np.round(np.stack([c - p[:, None], c + p[:, None]], axis=2)).astype(np.int32).reshape(-1, 2, 2)
        cv2.polylines(image, list(jaws), False, (140, 30, 0), 1, cv2.LINE_AA)
        cv2.polylines(image, list(closing), False, (240, 110, 30), 1, cv2.LINE_AA)
    image[edges.edges] = 0  # last, so candidates never hide an edge
    return image


def _write_atomic(flag: str, path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` through ``write`` into a temporary file renamed into place; one-line
    :class:`ConfigError` naming ``flag`` and the path on any file-system error, nothing left behind.
    The place was checked first (:func:`outputs`)."""
    try:
        with atomic_paths([path]) as (temp,), open(temp, "wb") as fh:
            write(fh)
    except OSError as error:
        raise ConfigError(f"{flag}: cannot write {path} ({error.strerror or error})") from None


def write_png(path: Path, image: np.ndarray) -> None:
    """Write ``image`` to ``path`` as PNG, atomically (a temporary file renamed into place)."""
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise ConfigError(f"--preview: cannot encode {path}")
    _write_atomic("--preview", path, lambda fh: fh.write(data.tobytes()))


def save_npz(path: Path, candidates: Candidates) -> None:
    """Write the candidates' arrays, ``scene_id`` and the sampler as JSON to ``path`` (npz), atomically."""
    arrays: dict[str, Any] = dict(candidates.arrays())
    arrays["scene_id"] = np.array(candidates.scene_id)
    arrays["sampler_json"] = np.array(json.dumps(candidates.sampler))
    _write_atomic("--save", path, lambda fh: np.savez(fh, **arrays))


def outputs(args: SampleArgs) -> None:
    """The one output rule (:mod:`store.outputs`): --preview and --save never land on the scene,
    its sidecars or the gripper file, nor on a file of another kind; checked before anything is read."""
    check_outputs(
        [
            None if args.preview is None else Output("--preview", args.preview, "png", make_parents=False),
            None if args.save is None else Output("--save", args.save, "npz", make_parents=False),
        ],
        inputs=[*scene_inputs([args.path]), args.gripper],
    )


def main(argv: list[str]) -> int:
    args = tyro.cli(SampleArgs, args=argv, prog="binpick sample")
    outputs(args)
    overrides = {k: v for k, v in vars(args.overrides).items() if v is not None}
    gripper = Gripper.load(args.gripper).with_overrides(**overrides)
    roi = args.roi.region()
    scene = read_scene(args.path, args.scene.read_options())
    timings: dict[str, float] = {}
    start = time.perf_counter()
    heap_guards = args.guards.with_heap_height(heap_height_m(scene.source.path))  # a synthetic heap's height
    candidates, edges, guards = guarded_sample(scene, gripper, args.sampler, heap_guards, roi, timings=timings)
    seconds = time.perf_counter() - start
    if args.preview is not None:
        write_png(args.preview, render_preview(scene, candidates, edges, roi))
    if args.save is not None:
        save_npz(args.save, candidates)
    if args.json:
        print(json.dumps(summary(scene, candidates, seconds, timings, guards)))
    else:
        where = f"{scene.source.path}" + (f" [{scene.source.capture}]" if scene.source.capture else "")
        print(
            f"{where}: {len(candidates)} candidates in {seconds:.3f} s; {guard_line(guards.to_dict(), approach=False)}"
        )
    return 0
