"""``binpick inspect PATH... [--json] [--preview OUT.png]``: what is in scene files.

Per scene (every capture of a multi-capture file camera): format, size, valid fraction, depth
range and camera. A folder that is not itself an Ensenso file camera is searched recursively
(sidecars such as intrinsics or ground truth are not scenes). With ``--json``, one JSON object
per scene per line with the keys ``path, capture, format, width, height, valid_fraction,
z_min_m, z_median_m, z_max_m, camera, T_world_camera, content_hash, has_intensity``
(``camera.model`` is ``"pinhole"`` with ``fx, fy, cx, cy`` or ``"telecentric"`` with
``pixel_size_m``, both with ``width, height``). Any unreadable input: one line on stderr per
file, exit status 2, and no preview written.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import cv2
import numpy as np
import tyro

from cli.scene_args import SceneArgs
from store.errors import BinpickError, ConfigError, SceneFormatError, printable
from store.outputs import Output, check_outputs, scene_inputs
from store.read import ReadOptions, find_scenes, read_scenes
from store.readers.ensenso import is_file_camera_folder
from store.scene import Scene
from store.write import atomic_paths


@dataclass
class InspectArgs:
    """Report format, size, valid fraction, depth range and camera of scene files or folders."""

    paths: tyro.conf.Positional[list[Path]]
    """Scene files, Ensenso file cameras, or folders to search for scenes."""
    json: bool = False
    """One JSON object per scene per line instead of text."""
    preview: Path | None = None
    """Write a colourised depth image (PNG) here; with several scenes, OUT-0.png, OUT-1.png, ... (one per scene, in report order); PNGs already there are replaced."""
    scene: Annotated[SceneArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneArgs)


def report(scene: Scene) -> dict[str, Any]:
    """The JSON report of one scene (depths in metres, over valid pixels)."""
    z = scene.depth[scene.valid]
    return {
        "path": str(scene.source.path),
        "capture": scene.source.capture,
        "format": scene.source.format,
        "width": scene.width,
        "height": scene.height,
        "valid_fraction": round(scene.valid_fraction, 6),
        "z_min_m": float(z.min()) if z.size else None,
        "z_median_m": float(np.median(z)) if z.size else None,
        "z_max_m": float(z.max()) if z.size else None,
        "camera": scene.camera.to_dict(),
        "T_world_camera": np.asarray(scene.T_world_camera).tolist(),
        "content_hash": scene.source.content_hash,
        "has_intensity": scene.intensity is not None,
    }


def text_line(r: dict[str, Any]) -> str:
    cam = r["camera"]
    if cam["model"] == "pinhole":
        camera = f"pinhole fx={cam['fx']:.2f} fy={cam['fy']:.2f} cx={cam['cx']:.2f} cy={cam['cy']:.2f}"
    else:
        camera = f"telecentric pixel={cam['pixel_size_m'] * 1000:.4g} mm cx={cam['cx']:.2f} cy={cam['cy']:.2f}"
    name = r["path"] + (f" [{r['capture']}]" if r["capture"] else "")
    return (
        f"{name}: {r['format']} {r['width']}x{r['height']}, valid {100 * r['valid_fraction']:.1f} %, "
        f"z {r['z_min_m']:.4f} / {r['z_median_m']:.4f} / {r['z_max_m']:.4f} m (min/median/max), {camera}"
    )


def depth_preview(scene: Scene) -> np.ndarray:
    """(H, W, 3) uint8 BGR: depth coloured near = red .. far = blue (5th-95th percentile), invalid black."""
    z = scene.depth[scene.valid]
    lo, hi = np.percentile(z, [5, 95]) if z.size else (0.0, 1.0)
    scale = 255.0 / max(float(hi - lo), 1e-9)
    grey = np.clip((scene.depth - lo) * scale, 0, 255).astype(np.uint8)
    image = cv2.applyColorMap(255 - grey, cv2.COLORMAP_TURBO)
    image[~scene.valid] = 0
    label = f"{lo:.3f} m (red) .. {hi:.3f} m (blue)"
    height = max(12, scene.height // 40)
    cv2.putText(image, label, (5, height + 4), cv2.FONT_HERSHEY_SIMPLEX, height / 25, (255, 255, 255), 1, cv2.LINE_AA)
    return image


def _preview_paths(preview: Path, count: int) -> list[Path]:
    if count == 1:
        return [preview]
    return [preview.with_name(f"{preview.stem}-{i}{preview.suffix}") for i in range(count)]


def _write_png_atomic(path: Path, image: np.ndarray) -> None:
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise ConfigError(f"{path}: could not encode the preview")
    try:
        with atomic_paths([path]) as (temp,):
            temp.write_bytes(encoded.tobytes())
    except OSError as error:
        raise ConfigError(f"--preview: cannot write {path} ({error.strerror or error})") from None


def check_previews(previews: list[Path], paths: list[Path]) -> None:
    """The one output rule (:mod:`store.outputs`): no preview lands on a scene or a sidecar read."""
    if previews:
        outputs = [Output("--preview", path, "png", make_parents=False) for path in previews]
        check_outputs(outputs, inputs=scene_inputs(paths, search=True))


def _expand(path: Path) -> list[Path]:
    if path.is_dir() and not is_file_camera_folder(path):
        found = find_scenes(path)
        if not found:
            raise SceneFormatError(f"{path}: folder holds no scene files")
        return found
    return [path]


def collect(paths: list[Path], options: ReadOptions) -> tuple[list[Scene], list[BinpickError]]:
    """Read every scene under ``paths``; errors are collected, one per unreadable file."""
    scenes: list[Scene] = []
    errors: list[BinpickError] = []
    for path in paths:
        try:
            expanded = _expand(path)
        except BinpickError as error:
            errors.append(error)
            continue
        for scene_path in expanded:
            try:
                scenes += read_scenes(scene_path, options)
            except BinpickError as error:
                errors.append(error)
            except MemoryError:
                errors.append(SceneFormatError(f"{scene_path}: too large to load into memory"))
    return scenes, errors


def main(argv: list[str]) -> int:
    args = tyro.cli(InspectArgs, args=argv, prog="binpick inspect")
    if not args.paths:
        raise ConfigError("give at least one PATH (a scene file, an Ensenso file camera or a folder)")
    options = args.scene.read_options()
    check_previews([] if args.preview is None else [args.preview], args.paths)
    scenes, errors = collect(args.paths, options)
    for scene in scenes:
        r = report(scene)
        print(json.dumps(r) if args.json else printable(text_line(r)))
    for error in errors:
        print(printable(f"binpick inspect: error: {error}"), file=sys.stderr)
    if errors:
        return 2
    if args.preview is not None:
        previews = _preview_paths(args.preview, len(scenes))
        check_previews(previews, args.paths)  # OUT-0.png, ...: once the number of scenes is known
        for scene, out in zip(scenes, previews, strict=True):
            _write_png_atomic(out, depth_preview(scene))
    return 0
