"""``binpick bench`` section ``load``: median time to load the shared Ensenso capture and a TIFF.

- ``load_ensenso_ms``: the shared N35 file camera (``../shared/data/real/.../*.zip``), read,
  rectified, stereo-matched and reprojected (warm: rectification maps cached, as when the same
  camera's captures are loaded one after another); ``load_ensenso_cold_ms`` the first load.
- ``load_tiff_ms``: a 1280x1024 point-map TIFF (+ camera JSON + left image) written to a temp dir
  from that capture (or from a synthetic plane when the shared data is absent), uncompressed as
  NxLib writes it; ``load_tiff_zlib_ms`` the same file zlib-compressed (``compress=True``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.timing import median_ms
from store.camera import PinholeCamera
from store.read import read_scene
from store.readers import ensenso
from store.scene import Scene, SceneSource
from store.write import write_point_map_tiff

_CAPTURE = Path("shared") / "data" / "real" / "ensenso_n35_bins" / "13126031178767_150457.zip"


def find_real_ensenso_zip() -> Path:
    """The shared Ensenso N35 capture: beside the checkout (an editable install), else beside the
    working folder; the checkout's path when neither exists (callers test ``.exists()``)."""
    beside_checkout = Path(__file__).resolve().parents[2] / _CAPTURE
    beside_cwd = Path.cwd().resolve().parent / _CAPTURE
    return next((p for p in (beside_checkout, beside_cwd) if p.exists()), beside_checkout)


def _plane_scene() -> Scene:
    camera = PinholeCamera(1280, 1024, 1473.9, 1473.9, 640.0, 512.0)
    depth = np.full((1024, 1280), 0.5, dtype=np.float32)
    return Scene(depth, depth > 0, camera, SceneSource(Path("plane"), "synthetic", "0" * 64))


def run(quick: bool) -> dict[str, Any]:
    repeats = 3 if quick else 10
    results: dict[str, Any] = {}
    capture = find_real_ensenso_zip()
    if capture.exists():
        ensenso._MAPS.clear()
        start = time.perf_counter()
        scene = read_scene(capture)
        results["load_ensenso_cold_ms"] = round(1000 * (time.perf_counter() - start), 1)
        results["load_ensenso_ms"] = median_ms(lambda: read_scene(capture), repeats)
    else:
        scene = _plane_scene()
        results["load_ensenso_ms"] = None
        results["load_ensenso_note"] = f"shared capture not found: {capture}"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "pointmap.tiff"
        write_point_map_tiff(path, scene)
        results["load_tiff_ms"] = median_ms(lambda: read_scene(path), repeats)
        zipped = Path(tmp) / "pointmap-zlib.tiff"
        write_point_map_tiff(zipped, scene, compress=True)
        results["load_tiff_zlib_ms"] = median_ms(lambda: read_scene(zipped), repeats)
    return results
