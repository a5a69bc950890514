"""``binpick bench`` section ``matcher``: the Ensenso reader's stereo matcher, setting by setting.

Each setting rebuilds the shared N35 capture's depth with :func:`store.readers.ensenso.reconstruct`
and reports, at full resolution:

- ``valid``: valid fraction of the image; ``columns``: fraction of columns with any depth;
- ``right_bin``: valid fraction of the right bin's window (rows 150-750, columns 900-1180),
  ``left_bin`` of the left bin's (rows 125-735, columns 175-535);
- ``plate_rms_mm``: RMS of the calibration plate's points (rows 260-600, columns 470-820) about
  their plane, after dropping the worst 5 % (:func:`plane_rms_mm`);
- ``outliers``: fraction of valid pixels more than 3 mm from the median of their 5x5
  neighbourhood (isolated or noisy depth);
- ``bleed``: in the right bin's window, the fraction of dark pixels (grey < 65) within 8 px of a
  bright object (grey > 110: spheres, fittings) that took that object's depth (within 8 mm of the
  nearest object depth within 10 px): a larger matching window widens the objects' silhouettes
  (depth outside the objects; a proxy, as nothing here has ground truth);
- ``ms``: median time of the matching (rectification to depth; decoding excluded).

``python -m bench.matcher`` prints the same as a Markdown table.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bench.load import find_real_ensenso_zip
from store.camera import PinholeCamera, pixel_grid
from store.readers import ensenso, ensenso_json
from store.readers.ensenso import MatcherSettings

PLATE = (slice(260, 600), slice(470, 820))
RIGHT_BIN = (slice(150, 750), slice(900, 1180))
LEFT_BIN = (slice(125, 735), slice(175, 535))

_OLD = MatcherSettings(block_size=5, fill=False, pad=False)
#: (name, changes to the JSON's values, matcher settings); the first is the reader before issue 17
SETTINGS: list[tuple[str, dict[str, Any], MatcherSettings]] = [
    ("before: no padding, min -190, 5 px block", {"min_disparity": -190}, _OLD),
    ("padding", {"min_disparity": -190}, dataclasses.replace(_OLD, pad=True)),
    ("+ JSON scaled range (min -191)", {}, dataclasses.replace(_OLD, pad=True)),
    ("+ 7 px block", {}, MatcherSettings(fill=False)),
    ("+ Filling (the default)", {}, MatcherSettings()),
    ("5 px block", {}, MatcherSettings(block_size=5)),
    ("9 px block", {}, MatcherSettings(block_size=9)),
    ("11 px block", {}, MatcherSettings(block_size=11)),
    ("mode HH (8 paths)", {}, MatcherSettings(mode="hh")),
    ("mode 3-way", {}, MatcherSettings(mode="3way")),
    ("mode HH4", {}, MatcherSettings(mode="hh4")),
    ("left-right check off", {}, MatcherSettings(left_right="off")),
    ("mirrored left-right check", {}, MatcherSettings(left_right="mirror")),
    (
        "mirrored left-right check, 4 px (JSON: ShadowingThreshold 1)",
        {"shadowing_threshold": 4},
        MatcherSettings(left_right="mirror"),
    ),
    ("uniqueness 5 (JSON: 10)", {"uniqueness_ratio": 5}, MatcherSettings()),
    ("no median (JSON: radius 1)", {"median_radius": 0}, MatcherSettings()),
    ("no speckle filter (JSON: 150 px)", {"speckle_window": 0}, MatcherSettings()),
]


def plane_rms_mm(points: np.ndarray, drop: float = 0.05) -> float:
    """RMS (mm) of (N, 3) points in metres about their plane, refitted after dropping the worst ``drop``."""
    points = points.astype(np.float64)
    for first in (True, False):
        centre = points.mean(axis=0)
        normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
        residual = np.abs((points - centre) @ normal)
        if first:
            points = points[residual <= np.quantile(residual, 1 - drop)]
    return float(1000 * np.sqrt(np.mean(residual**2)))


def bleed(depth: np.ndarray, valid: np.ndarray, grey: np.ndarray) -> float:
    """The ``bleed`` of the module docstring; depth (H, W) metres, grey the rectified left image."""
    objects = cv2.morphologyEx((grey > 110).astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    near = cv2.dilate(objects, np.ones((17, 17), np.uint8)) > 0
    ring = near & ~(cv2.dilate(objects, np.ones((3, 3), np.uint8)) > 0) & (grey < 65)
    window = np.zeros_like(ring)
    window[RIGHT_BIN] = True
    ring &= window
    object_depth = np.where(valid & (objects > 0), depth, np.float32(np.inf)).astype(np.float32)
    nearest = cv2.erode(object_depth, np.ones((21, 21), np.uint8))
    taken = ring & valid & (np.abs(depth - nearest) < 0.008)
    return float(taken.sum() / max(int(ring.sum()), 1))


def load_capture(path: Path) -> tuple[np.ndarray, np.ndarray, ensenso.StereoCalibration]:
    """The first capture's raw left and right images (uint8) and its calibration."""
    with zipfile.ZipFile(path) as archive:
        capture = ensenso.captures_in(archive.namelist())[0]
        node = ensenso_json.parse_json(archive.read(capture.calib), path)
        images = [
            cv2.imdecode(np.frombuffer(archive.read(n), np.uint8), cv2.IMREAD_GRAYSCALE)
            for n in (capture.left, capture.right)
        ]
    return images[0], images[1], ensenso.parse_calibration(node, str(path))


def measure(
    left: np.ndarray, right: np.ndarray, calib: ensenso.StereoCalibration, settings: MatcherSettings, repeats: int
) -> dict[str, Any]:
    """The keys of the module docstring for one calibration and matcher setting."""
    ensenso.reconstruct(left, right, calib, settings)  # rectification maps cached, as in the app
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        depth, valid, grey = ensenso.reconstruct(left, right, calib, settings)
        times.append(time.perf_counter() - start)
    P = calib.P[0]
    camera = PinholeCamera(calib.size[0], calib.size[1], P[0, 0], P[1, 1], P[0, 2], P[1, 2])
    plate = camera.lift(pixel_grid(*calib.size), depth)[PLATE][valid[PLATE]]
    depth_mm = np.clip(depth * 1000, 0, 65535).astype(np.uint16)
    near = np.abs(cv2.medianBlur(depth_mm, 5).astype(np.float32) - depth_mm)[valid] > 3
    return {
        "valid": round(float(valid.mean()), 4),
        "bleed": round(bleed(depth, valid, grey), 4),
        "columns": round(float(valid.any(axis=0).mean()), 4),
        "right_bin": round(float(valid[RIGHT_BIN].mean()), 4),
        "left_bin": round(float(valid[LEFT_BIN].mean()), 4),
        "plate_rms_mm": round(plane_rms_mm(plate), 3) if len(plate) > 3 else None,
        "outliers": round(float(near.mean()), 4),
        "ms": round(1000 * statistics.median(times), 1),
    }


def sweep(path: Path, repeats: int = 3, names: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """``{setting name: measure(...)}`` for every (or the named) setting of :data:`SETTINGS`."""
    left, right, calib = load_capture(path)
    results = {}
    for name, changes, settings in SETTINGS:
        if names is None or name in names:
            results[name] = measure(left, right, dataclasses.replace(calib, **changes), settings, repeats)
    return results


def run(quick: bool) -> dict[str, Any]:
    path = find_real_ensenso_zip()
    if not path.exists():
        return {"matcher": {"note": f"shared capture not found: {path}"}}
    names = [SETTINGS[0][0], SETTINGS[4][0]] if quick else None
    return {"matcher": sweep(path, repeats=1 if quick else 3, names=names)}


def markdown(results: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| setting | valid | columns | right bin | left bin | plate RMS (mm) | outliers | bleed | time (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['valid']:.3f} | {r['columns']:.3f} | {r['right_bin']:.3f} | {r['left_bin']:.3f} "
            f"| {r['plate_rms_mm']} | {r['outliers']:.3f} | {r['bleed']:.3f} | {r['ms']:.0f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    found = run(quick="--quick" in sys.argv)["matcher"]
    print(json.dumps(found) if "--json" in sys.argv else markdown(found))
