"""App benchmarks for ``binpick bench`` (section ``app``).

- ``label_to_next_ms``: median server-side time from a label hotkey's callback to the next
  candidate drawn (durable database write, recolouring, highlight, gripper, approach arrow, crop,
  physics hints, panel and camera), on a 1280 x 1024 scene. Target <= 50 ms.
- ``scene_switch_ms``: median server-side time to switch to a 1280 x 1024 scene not yet loaded
  (read from disk, sample, score, register in the database, send the cloud and the candidates).
  Target <= 1.5 s. ``scene_switch_warm_ms``: the same for a scene already loaded.
- ``browser_first_render_s``: headless Chromium (software WebGL), from loading the page to a
  3D view that is not blank; None when Chromium is not installed.
- ``browser_key_to_next_ms``: ``{"one": {"median", "p90"}, "two": {...}}``, key press (F) to the
  panel showing the next candidate's id, measured in the page, one operator and two at once
  (``bench/browser_latency.py``); ``browser_first_render``: the first visit's breakdown (page
  loaded, websocket connected, first panel, first non-blank canvas, seconds from navigation).
- ``key_to_3d_ms`` / ``two_operators_key_to_3d_ms``: ``{"median", "p90", "presses",
  "arrival_to_drawn_median", "next_frame_median", "next_frame_p90"}``, key press (F) to the end of
  the first animation frame after the message that moves the selection highlight arrived, in the
  page, one operator and two at once (``next_frame_*``: to the callback after that frame, once the
  software GPU finished drawing it);
  ``key_to_panel_ms`` / ``two_operators_key_to_panel_ms`` the same presses' panel figures beside
  them, and ``browser_load_average`` the machine's load (1, 5, 15 min) before and after.

Scenes: the sample scenes when there are 1280 x 1024 ones, else synthetic bins of boxes written
as point-map TIFFs. Scores: the default model when there is one, else the sampler's quality.
"""

from __future__ import annotations

import contextlib
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from annotator.catalog import SceneCatalog, SceneEntry
from annotator.factory import make_catalog, make_scorer
from annotator.grasps import Scorer
from annotator.labels import LabelBook
from bench.fake_browser import FakeBrowser, wait_for_views
from model.gripper import Gripper
from model.grippers import default_gripper_file
from store.camera import PinholeCamera, pixel_grid
from store.read import find_scenes, read_scene
from store.scene import Scene, SceneSource, sha256_arrays
from viewer.app import AppConfig, BinpickApp

ROOT = Path(__file__).resolve().parent.parent
W, H = 1280, 1024


def synthetic_bin(seed: int) -> Scene:
    """A 1280 x 1024 pinhole view of a floor at 0.9 m with a dozen boxes on it."""
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(W, H, fx=1400.0, fy=1400.0, cx=W / 2, cy=H / 2)
    uv = pixel_grid(W, H)
    depth = np.full((H, W), 0.9, np.float32)
    for _ in range(12):  # a loop over boxes, each vectorised over the image
        z = rng.uniform(0.80, 0.86)
        cx, cy = rng.uniform(-0.12, 0.12), rng.uniform(-0.09, 0.09)
        hx, hy, a = rng.uniform(0.012, 0.025), rng.uniform(0.012, 0.03), rng.uniform(0, np.pi)
        at_z = cam.lift(uv, np.asarray(z))  # every pixel on the box's top plane
        x, y = at_z[..., 0] - cx, at_z[..., 1] - cy
        xr, yr = np.cos(a) * x + np.sin(a) * y, -np.sin(a) * x + np.cos(a) * y
        inside = (np.abs(xr) <= hx) & (np.abs(yr) <= hy) & (depth > z)
        depth[inside] = z
    depth += rng.normal(0, 0.0003, depth.shape).astype(np.float32)
    valid = rng.random((H, W)) > 0.05
    depth[~valid] = 0.0
    intensity = np.clip(255 * (1.0 - (depth - 0.78) / 0.15), 0, 255).astype(np.uint8)
    source = SceneSource(Path(f"synthetic-bin-{seed}"), "synthetic", sha256_arrays(depth))
    return Scene(depth=depth, valid=valid, camera=cam, source=source, intensity=intensity)


def _scenes(folder: Path, n: int) -> list[Path]:
    """n scene files of 1280 x 1024: sample scenes of that size, topped up with synthetic bins."""
    found = []
    try:
        for path in find_scenes(ROOT / "sample_scenes"):
            s = read_scene(path)
            if (s.width, s.height) == (W, H):
                found.append(path)
            if len(found) == n:
                return found
    except Exception:  # sample scenes are optional here
        pass
    from store.write import write_point_map_tiff

    for seed in range(n - len(found)):
        path = folder / f"bin-{seed}.tiff"
        write_point_map_tiff(path, synthetic_bin(seed))
        found.append(path)
    return found


def _scorer(gripper: Gripper) -> Scorer:
    """The default model when it loads, else the sampler's quality."""
    try:
        return make_scorer(gripper)
    except Exception:
        return make_scorer(gripper, use_model=False)


def run(quick: bool = False) -> dict[str, Any]:
    """``{"app": {...}}`` (module docstring); viser's own banner goes to stderr, not into the JSON."""
    with contextlib.redirect_stdout(sys.stderr):
        return {"app": _run(quick)}


def _run(quick: bool) -> dict[str, Any]:
    from store.db import LabelStore

    gripper = Gripper.load(default_gripper_file())
    n_scenes = 3 if quick else 7
    labels = 15 if quick else 60
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        paths = _scenes(folder, n_scenes)
        store = LabelStore.open(folder / "bench.db")
        book = LabelBook(store)
        scorer = _scorer(gripper)
        entries = [SceneEntry(p.name, path=p) for p in paths]
        catalog = make_catalog(entries, gripper, book, scorer=scorer, cache_size=n_scenes)
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        app = BinpickApp(server, catalog, AppConfig(operator="bench"))
        app_result: dict[str, Any] = {}
        browser = FakeBrowser(server.get_port())
        try:
            view = wait_for_views(app, 1)[0]
            _wait_loaded(catalog, 1)
            times = []
            for _ in range(labels):
                t0 = time.perf_counter()
                view.label("feasible")
                times.append((time.perf_counter() - t0) * 1000)
            cold = []
            for index in range(2, n_scenes, 2):  # each open prefetches the next: skip it
                _wait_loaded(catalog, index - 1)
                t0 = time.perf_counter()
                view.open_scene(index)
                cold.append((time.perf_counter() - t0) * 1000)
            warm = []
            for index in (0, 1, 0):
                t0 = time.perf_counter()
                view.open_scene(index)
                warm.append((time.perf_counter() - t0) * 1000)
            app_result = {
                "label_to_next_ms": round(statistics.median(times), 2),
                "label_to_next_p90_ms": round(float(np.percentile(times, 90)), 2),
                "scene_switch_ms": round(statistics.median(cold), 1),
                "scene_switch_warm_ms": round(statistics.median(warm), 1),
                "candidates_per_scene": int(np.median(list(catalog.sizes.values()))),
                "scorer": scorer.version or "sampler quality",
                "scenes": "sample_scenes" if not str(paths[0]).startswith(tmp) else "synthetic 1280x1024 bins",
            }
            app_result["browser_first_render_s"] = _browser_first_render(server.get_port())
            app_result.update(_browser_latency([str(paths[0])], presses=10 if quick else 20))
        finally:
            browser.close()
            server.stop()
            store.close()
    return app_result


def _wait_loaded(catalog: SceneCatalog, index: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while index < len(catalog) and not catalog.is_loaded(index) and time.monotonic() < deadline:
        time.sleep(0.05)


def _browser_latency(scene_args: list[str], presses: int) -> dict[str, Any]:
    """``browser_key_to_next_ms`` (one and two operators) and ``browser_first_render`` (where the
    first render's time goes), on a ``binpick serve`` of its own; empty without Chromium."""
    try:
        from bench.browser_latency import browser_benchmark

        out = browser_benchmark(scene_args, presses) or {}
    except Exception as error:  # a browser that did not start is a missing figure, not a failed bench
        print(f"bench app: browser latency not measured ({error})", file=sys.stderr)
        return {}
    panel, in_3d = out.get("browser_key_to_next_ms"), out.pop("browser_key_to_3d_ms", None)
    if isinstance(panel, dict) and isinstance(in_3d, dict):
        out["key_to_panel_ms"], out["two_operators_key_to_panel_ms"] = panel.get("one"), panel.get("two")
        out["key_to_3d_ms"], out["two_operators_key_to_3d_ms"] = in_3d.get("one"), in_3d.get("two")
        load = out.get("browser_load_average", {})
        print(
            f"bench app: key -> panel {panel.get('one')} alone, {panel.get('two')} two operators; "
            f"key -> 3D selection drawn {in_3d.get('one')} alone, {in_3d.get('two')} two operators; "
            f"load average {load}",
            file=sys.stderr,
        )
    return out


def _browser_first_render(port: int) -> float | None:
    try:
        from bench.browser import CHROMIUM, chromium_page, open_and_render

        if not CHROMIUM.exists():
            return None
        with chromium_page() as page:
            return round(open_and_render(page, f"http://127.0.0.1:{port}").first_render_s, 2)
    except Exception:
        return None
