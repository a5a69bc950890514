"""``binpick predict SCENE [--json] [--top K] [--preview OUT.png] [--model CKPT] [--gripper FILE]``

Samples the scene's antipodal candidates, crops and scores all of them with the CNN's quality
head, runs the pose decoder on the best K, lifts each heatmap peak to a 3D approach and prints
the K grasps as 6-DoF poses. ``--json`` prints one object::

    {"path", "scene_id", "model", "gripper", "candidates": N, "roi", "sampling", "guards",
     "seconds": {"read", "sample", "score", "approach"},
     "collision_check",
     "grasps": [{"rank", "candidate" (16 hex id), "score", "T_camera_gripper" (4x4, camera frame, m),
                 "approach" (unit, the direction the gripper moves in), "closing" (unit),
                 "width_m", "center_m", "center_uv", "dot_uv", "angle_rad", "tilt_deg",
                 "observed_hits" (with --collision-check)}, ...]}

``--collision-check`` lists first, of the 40 best-scored candidates, those whose gripper (fingers
and palm swept along the predicted approach) has no point of the depth inside it
(:mod:`model.collision`), each group in score order; ``observed_hits`` counts the sampled points.

``guards`` reports the real-depth guards (:mod:`model.guards`, on by default: the working depth
range, estimated from the scene's support plane unless ``--depth-min-m`` / ``--depth-max-m`` give
it, candidates dropped per reason, approaches whose tilt was limited); ``--guards.no-enabled``
turns them off, ``--guards.max-height-m``, ``--guards.max-tilt-deg``, ... tune them.

``--preview`` draws the depth image with the K grasp rectangles (the best in green, the others in
yellow, numbered by rank; the jaws drawn thick) and each approach dot in red with a line from the
rectangle's centre, like the paper's Fig. 10. The gripper is ``--gripper FILE`` or else the one
stored with the model.

The scene is sampled as the app samples it (:class:`annotator.factory.SceneSampling`, shared
with ``binpick serve`` and ``binpick picks import``), so each grasp's ``candidate`` id is one the
app shows and a robot's pick log may name (``"sampling": "app"``). A synthetic scene with a
ground-truth sidecar ranks only those of the app's candidates that sampling inside its bin's rim
would keep (contacts inside the rim, none on the bin's floor: the guards are fitted inside it;
``"roi": "ground-truth bin"``, as the training data was sampled; ``--no-bin-from-ground-truth``
ranks them all; ``--max-candidates`` below the sampler's 2000 keeps the best of the app's).
``--depth-min-m`` / ``--depth-max-m``, ``--roi-polygon`` / ``--roi-box-min --roi-box-max``, a
larger ``--max-candidates`` and the ``--guards.*`` flags but ``--guards.max-tilt-deg`` sample
differently (``"sampling": "flags"``): the ids are then those of ``binpick serve`` given the same
flags, and ``binpick picks import`` knows them only for a scene the app stored so.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tyro

from cli.sample import RoiArgs
from cli.scene_args import SceneArgs
from model.collision import CollisionCheckConfig
from model.guards import GuardConfig, guard_line
from store.errors import ConfigError
from store.outputs import Output, check_outputs, scene_inputs
from store.write import atomic_file

#: what the text output says of candidate ids sampled with other flags than the app's defaults
FLAGS_SAMPLING = (
    "sampled with these flags, not the app's defaults: binpick picks import knows them only for a scene "
    "binpick serve stored with the same flags (log the pose instead)"
)


@dataclass
class PredictArgs:
    """Score a scene's candidates with the CNN and print the best 6-DoF grasps."""

    path: tyro.conf.Positional[Path]
    """Scene file or Ensenso file camera."""
    json: bool = False
    """Print one JSON object instead of text."""
    top: int = 5
    """How many grasps to print (K)."""
    preview: Path | None = None
    """Write a PNG of the depth image with the K grasps and their approach dots (a PNG already there is replaced)."""
    model: Path | None = None
    """Checkpoint folder (default: the committed models/default/)."""
    gripper: Path | None = None
    """Gripper file (TOML/JSON); default: the gripper stored with the model."""
    max_candidates: int | None = None
    """Cap on sampled candidates (the sampler's default otherwise)."""
    device: str | None = None
    """Torch device (default: cuda when available, else cpu)."""
    bin_from_ground_truth: bool = True
    """Synthetic scenes with a ground-truth sidecar (<stem>.gt.json) and no --roi flag: rank only the candidates inside
    its bin's rim (as the training data was sampled); --no-bin-from-ground-truth ranks all of the app's candidates."""
    depth_min_m: float | None = None
    """Nearest depth (m) of the working range (default: estimated from the scene, see --guards.*)."""
    depth_max_m: float | None = None
    """Farthest depth (m) of the working range (default: estimated from the scene)."""
    scene: Annotated[SceneArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneArgs)
    roi: Annotated[RoiArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=RoiArgs)
    guards: GuardConfig = field(default_factory=GuardConfig)
    """Real-depth guards (model.guards): working volume, narrow / tilted candidates, approach tilt."""
    collision_check: bool = False
    """Of the 40 best, list first the grasps whose gripper on its approach hits nothing seen in the depth (model.collision)."""
    vertical_fallback: bool = False
    """With --collision-check: a grasp whose predicted approach hits something seen and whose straight-down approach does not comes straight down ("vertical_fallback" per grasp)."""
    check: CollisionCheckConfig = field(default_factory=CollisionCheckConfig)
    """The collision check's volume and tolerance (--check.margin-m, --check.max-hits, ...)."""


def predict(args: PredictArgs) -> dict[str, Any]:
    from model.inference import load_model, predict_scene
    from store.read import read_scene

    if args.top < 1:
        raise ConfigError(f"--top must be at least 1, got {args.top}")
    check_outputs(  # the one output rule (store.outputs), before the model or the scene is read
        [None if args.preview is None else Output("--preview", args.preview, "png")],
        inputs=[*scene_inputs([args.path]), args.gripper, args.model],
    )
    options = args.scene.read_options()
    model = load_model(args.model, device=args.device)  # a bad --model fails before the scene is read
    t0 = time.perf_counter()
    scene = read_scene(args.path, options)
    read_s = time.perf_counter() - t0
    gripper = _gripper(args, model)
    sampling = _sampling(args)
    if args.vertical_fallback and not args.collision_check:
        raise ConfigError("--vertical-fallback needs --collision-check (it falls back where the check finds a block)")
    check = args.check if args.collision_check else None
    t1 = time.perf_counter()
    candidates, report = sampling.sampler(gripper).sample_with_report(scene)  # the app's candidates
    roi_source = "flags" if sampling.roi is not None else None
    if sampling.roi is None and args.bin_from_ground_truth:
        bin_roi = _bin_roi_from_ground_truth(args.path)
        if bin_roi is not None:
            candidates, report = in_bin(scene, candidates, bin_roi.mask(scene), sampling, gripper)
            roi_source = "ground-truth bin"
    sample_s = time.perf_counter() - t1
    ranked = predict_scene(scene, model, gripper, top_k=args.top, candidates=candidates, guards=args.guards,
                           collision_check=check, vertical_fallback=args.vertical_fallback)  # fmt: skip
    if ranked.approach.tilt_clamped is not None:
        report.tilt_clamped = int(ranked.approach.tilt_clamped.sum())
    grasps = ranked.to_json()
    for row, approach in zip(grasps, ranked.approach.approach, strict=True):
        row["tilt_deg"] = round(float(np.degrees(np.arccos(np.clip(approach[2], -1.0, 1.0)))), 2)
    seconds = {"read": read_s, **ranked.seconds, "sample": sample_s}
    result = {
        "path": str(args.path),
        "scene_id": scene.scene_id,
        "model": str(model.checkpoint.path),
        "gripper": gripper.name,
        "candidates": len(ranked.candidates),
        "roi": roi_source,
        "sampling": "app" if sampling.gives_the_apps_ids() else "flags",
        "guards": report.to_dict(),
        "collision_check": check.to_dict() if check is not None else None,
        "seconds": {k: round(v, 4) for k, v in seconds.items()},
        "grasps": grasps,
    }
    if args.preview is not None:
        write_preview(args.preview, scene, ranked)
        result["preview"] = str(args.preview)
    return result


def _gripper(args: PredictArgs, model):
    """``--gripper FILE``, else the gripper stored with the model."""
    from model.gripper import Gripper

    if args.gripper is not None:
        return Gripper.load(args.gripper)
    if model.gripper is None:
        raise ConfigError(f"{model.checkpoint.path}: the model stores no complete gripper; pass --gripper FILE")
    return model.gripper


def _sampling(args: PredictArgs):
    """How the scene is sampled: the app's configuration (:class:`annotator.factory.SceneSampling`)
    with predict's sampling flags (none given: the app's default, whose ids ``picks import`` knows)."""
    from annotator.factory import SceneSampling

    return SceneSampling.from_flags(
        args.depth_min_m, args.depth_max_m, args.guards, args.roi.region(), args.max_candidates
    )


def in_bin(scene, candidates, rim: np.ndarray, sampling, gripper):
    """Those of the app's ``candidates`` that sampling inside the bin would keep, and the guards'
    report of the bin: both contacts inside the (H, W) bool ``rim`` mask and in the working volume
    the guards estimate there, none on the bin's floor (:mod:`model.guards`, fitted inside the rim)."""
    from model.guards import filter_candidates, working_volume
    from store.synthetic import heap_height_m

    guards = sampling.guards.with_heap_height(heap_height_m(scene.source.path))  # a synthetic heap's height
    low, high = sampling.config.depth_min_m, sampling.config.depth_max_m
    working, report = working_volume(scene, guards, gripper.opening_max_m, low, high, rim)
    inside = inside_region(candidates, rim if working is None else rim & working)
    return filter_candidates(inside, guards, report), report


def inside_region(candidates, mask: np.ndarray):
    """The candidates whose two contacts both lie where the (H, W) bool ``mask`` is True (as the
    sampler's region of interest keeps contacts), in their order; their ids are unchanged."""
    h, w = mask.shape
    uv = np.round(candidates.contacts_uv).astype(np.int64)  # (N, 2, 2) pixels
    u, v = np.clip(uv[..., 0], 0, w - 1), np.clip(uv[..., 1], 0, h - 1)
    on_image = np.all((uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h), axis=1)
    return candidates.subset(on_image & np.all(mask[v, u], axis=1))


def _bin_roi_from_ground_truth(path: Path):
    """The bin rim of a synthetic scene's sidecar as a region of interest, or None (no sidecar, no sim extra)."""
    try:
        from sim.dataset import bin_roi
        from sim.ground_truth import gt_path_for, read_ground_truth
    except ImportError:
        return None
    sidecar = gt_path_for(path)
    if not sidecar.exists():
        return None
    return bin_roi(read_ground_truth(sidecar))


def depth_image(scene) -> np.ndarray:
    """(H, W, 3) uint8 BGR: valid depth in grey (near bright), holes dark blue."""
    z = scene.depth[scene.valid]
    out = np.zeros((scene.height, scene.width, 3), np.uint8)
    out[...] = (60, 20, 20)
    if z.size:
        p1, q25, q75, p99 = np.percentile(z, [1, 25, 75, 99])
        iqr = q75 - q25  # robust range: stereo outliers metres away would flatten the rest
        lo, hi = max(p1, q25 - 3 * iqr), min(p99, q75 + 3 * iqr)
        grey = np.clip((hi - scene.depth) / max(hi - lo, 1e-6), 0, 1) * 200 + 40
        out[scene.valid] = grey[scene.valid, None].astype(np.uint8)
    return out


def rectangle_corners(
    center_uv: np.ndarray, angle_rad: np.ndarray, width_px: np.ndarray, finger_px: np.ndarray
) -> np.ndarray:
    """(K, 4, 2) image pixels of grasp rectangles: jaw 1 (two corners), then jaw 2."""
    e1 = np.stack([np.cos(angle_rad), np.sin(angle_rad)], axis=1)
    e2 = np.stack([-np.sin(angle_rad), np.cos(angle_rad)], axis=1)
    hw = (width_px / 2)[:, None] * e1
    hd = (np.maximum(finger_px, 2.0) / 2)[:, None] * e2
    c = center_uv
    return np.stack([c - hw - hd, c - hw + hd, c + hw + hd, c + hw - hd], axis=1)


def write_preview(path: Path, scene, ranked) -> None:
    """Draw the ranked grasps on the depth image (see the module docstring) and write a PNG."""
    import cv2

    image = depth_image(scene)
    a, c = ranked.approach, ranked.candidates
    k = a.index
    corners = rectangle_corners(
        c.center_uv[k].astype(np.float64),
        c.angle_rad[k].astype(np.float64),
        c.width_px[k].astype(np.float64),
        c.finger_px[k].astype(np.float64),
    )
    thick = max(1, round(scene.width / 640))
    for rank in reversed(range(len(k))):  # best drawn last, on top
        colour = (0, 220, 0) if rank == 0 else (0, 215, 255)
        p = np.round(corners[rank]).astype(np.int32)
        cv2.line(image, tuple(p[1]), tuple(p[2]), colour, thick)
        cv2.line(image, tuple(p[3]), tuple(p[0]), colour, thick)
        cv2.line(image, tuple(p[0]), tuple(p[1]), colour, 3 * thick)  # jaws
        cv2.line(image, tuple(p[2]), tuple(p[3]), colour, 3 * thick)
        centre = tuple(np.round(c.center_uv[k[rank]]).astype(np.int32))
        dot = tuple(np.round(a.dot_uv[rank]).astype(np.int32))
        cv2.line(image, centre, dot, (0, 0, 255), thick)
        cv2.circle(image, dot, 3 * thick, (0, 0, 255), -1)
        cv2.putText(image, str(rank + 1), tuple(p[2] + 3), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * thick, colour, thick)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise ConfigError(f"{path}: cannot write the preview")
    with atomic_file(path) as tmp:
        tmp.write_bytes(encoded.tobytes())


def _text(result: dict[str, Any]) -> str:
    lines = [
        f"{result['path']}: {result['candidates']} candidates, best {len(result['grasps'])} "
        f"(model {result['model']}, gripper {result['gripper']}; "
        + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in result["seconds"].items())
        + ")"
    ]
    if result.get("guards"):
        lines.append("  " + guard_line(result["guards"]))
    if result["sampling"] != "app":
        lines.append(f"  candidate ids: {FLAGS_SAMPLING}")
    for g in result["grasps"]:
        t = np.asarray(g["T_camera_gripper"])[:3, 3]
        lines.append(
            f"  #{g['rank']:<2} {g['candidate']}  score {g['score']:.3f}  width {g['width_m'] * 1000:.1f} mm  "
            f"centre [{t[0]:+.3f} {t[1]:+.3f} {t[2]:.3f}] m  approach [{g['approach'][0]:+.3f} {g['approach'][1]:+.3f} "
            f"{g['approach'][2]:+.3f}] (tilt {g['tilt_deg']:.1f} deg)"
        )
    if "preview" in result:
        lines.append(f"preview: {result['preview']}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    args = tyro.cli(PredictArgs, args=argv, prog="binpick predict")
    result = predict(args)
    print(json.dumps(result) if args.json else _text(result))
    if not result["grasps"]:
        print(f"binpick predict: {args.path}: no grasp candidates found", file=sys.stderr)
    return 0
