"""Pick-log benchmarks for ``binpick bench`` (section ``picks``).

- ``import_10k_s``: ``binpick picks import`` of 10,000 log lines over 20 scenes of 1280 x 1024 into
  a new database, everything timed: reading the log, reading and sampling every scene (the
  sampler and gripper of ``serve``), matching the poses, one transaction of scenes, candidates,
  attempts and robot label events. Target <= 10 s. Lines: a third name a candidate, a third
  log a pose within 1 mm of one (matched), a third a pose 20 mm off (a candidate is made).
  ``import_10k_cpu_s``: the process's CPU seconds of it (both cores count; on a machine shared
  with other work the wall time grows with ``load_average``, given). ``reimport_10k_s``: the same
  log again (everything a duplicate).
- ``open_pick_ms``: median server-side time to open an attempt in the Picks tab when its scene
  is loaded already (select, executed gripper, approach path, swept points, alternatives, crop,
  panel), on a 1280 x 1024 scene. Target <= 300 ms.

``--quick``: 5 scenes and 2,500 lines (the keys keep their names).
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from annotator.catalog import SceneEntry
from annotator.factory import make_catalog, make_reader, make_sampler, make_scorer
from annotator.labels import LabelBook
from annotator.pick_match import MatchConfig
from annotator.picks import PickLogImporter
from bench.app import _scenes
from bench.fake_browser import FakeBrowser, wait_for_views
from model.approach import four_dof_poses
from model.gripper import Gripper
from model.grippers import default_gripper_file
from store.candidates import id_to_hex
from store.db import LabelStore
from viewer.app import AppConfig, BinpickApp

CAUSES = (None, "missed", "slipped", "collision", "dropped")


def bench_scenes(folder: Path, n: int) -> list[Path]:
    """n distinct 1280 x 1024 scenes: the sample scenes of that size, then copies of them with the
    depth moved by a tenth of a millimetre per copy (another content hash: another scene; the
    same heaps, so sampling costs what it costs on the samples), written as point-map TIFFs."""
    import dataclasses

    from store.scene import SceneSource, sha256_arrays
    from store.write import write_point_map_tiff

    base = _scenes(folder, 4)
    reader = make_reader()
    out = list(base[:n])
    originals = [reader(p) for p in base]
    k = 0
    while len(out) < n:  # a few scene files, not a loop over pixels
        scene = originals[k % len(originals)]
        depth = np.where(scene.valid, scene.depth + 1e-4 * (1 + k // len(originals)), 0.0).astype(np.float32)
        source = SceneSource(folder / f"copy-{k}.tif", "synthetic", sha256_arrays(depth))
        copy = dataclasses.replace(scene, depth=depth, source=source, points=None)
        path = folder / f"copy-{k}.tif"
        write_point_map_tiff(path, copy)
        out.append(path)
        k += 1
    return out


def write_log(path: Path, scenes: list[Path], lines_per_scene: int) -> int:
    """A pick log of ``lines_per_scene`` attempts on each scene (module docstring); returns its lines."""
    gripper = Gripper.load(default_gripper_file())
    reader, sampler = make_reader(), make_sampler(gripper)
    rng = np.random.default_rng(0)
    out = []
    for s, scene_path in enumerate(scenes):
        c = sampler(reader(scene_path))
        pick = rng.integers(0, len(c), lines_per_scene)
        poses = four_dof_poses(c.center_m[pick].astype(np.float64), c.closing_m[pick])
        kind = np.arange(lines_per_scene) % 3
        poses[kind == 1, :3, 3] += rng.normal(0, 0.0005, (int((kind == 1).sum()), 3))
        poses[kind == 2, :3, 3] -= poses[kind == 2, :3, 2] * 0.020
        hexes = id_to_hex(c.ids[pick])
        for i in range(lines_per_scene):  # writing the test input, not timed
            cause = CAUSES[i % len(CAUSES)]
            line: dict[str, Any] = {
                "scene": str(scene_path),
                "outcome": "success" if cause is None else "failure",
                "time": f"2026-12-{1 + s % 28:02d}T{i // 3600 % 24:02d}:{i // 60 % 60:02d}:{i % 60:02d}.000Z",
                "model_version": "bench",
                "attempt": i,
                "cycle": f"bench-{s}",
            }
            if cause:
                line["failure_cause"] = cause
            if kind[i] == 0:
                line["candidate_id"] = hexes[i]
            else:
                line["T_camera_gripper"] = poses[i].tolist()
                line["width_m"] = float(c.width_m[pick[i]])
            out.append(json.dumps(line))
    path.write_text("\n".join(out) + "\n")
    return len(out)


def run(quick: bool = False) -> dict[str, Any]:
    """``{"picks": {...}}`` (module docstring); viser's banner goes to stderr."""
    with contextlib.redirect_stdout(sys.stderr):
        return {"picks": _run(quick)}


def _run(quick: bool) -> dict[str, Any]:
    n_scenes, per_scene = (5, 500) if quick else (20, 500)
    gripper = Gripper.load(default_gripper_file())
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        scenes = bench_scenes(folder, n_scenes)
        log = folder / "picks.jsonl"
        lines = write_log(log, scenes, per_scene)
        result: dict[str, Any] = {"lines": lines, "scenes": len(scenes)}
        with LabelStore.open(folder / "import.db") as store:
            importer = PickLogImporter(store, make_reader(), make_sampler(gripper), gripper, MatchConfig())
            t0, c0 = time.perf_counter(), time.process_time()
            first = importer.run(log)
            result["import_10k_s"] = round(time.perf_counter() - t0, 2)
            result["import_10k_cpu_s"] = round(time.process_time() - c0, 2)
            result["load_average"] = round(os.getloadavg()[0], 1)
            t0 = time.perf_counter()
            again = importer.run(log)
            result["reimport_10k_s"] = round(time.perf_counter() - t0, 2)
            result.update(imported=first.imported, matched=first.matched, created=first.created)
            result["reimport_duplicates"] = again.duplicates
        result["open_pick_ms"] = _open_pick_ms(folder, scenes[0], gripper, repeats=5 if quick else 15)
    return result


def _open_pick_ms(folder: Path, scene: Path, gripper: Gripper, repeats: int) -> float:
    """Median ms of :meth:`viewer.picks_view.PicksView.open_pick` on attempts of a loaded scene."""
    log = folder / "one-scene.jsonl"
    write_log(log, [scene], 30)
    store = LabelStore.open(folder / "app.db")
    reader, sampler = make_reader(), make_sampler(gripper)
    PickLogImporter(store, reader, sampler, gripper, MatchConfig()).run(log)
    try:
        scorer = make_scorer(gripper)
    except Exception:
        scorer = make_scorer(gripper, use_model=False)
    catalog = make_catalog(
        [SceneEntry(scene.name, path=scene)], gripper, LabelBook(store), reader=reader, sampler=sampler, scorer=scorer
    )
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = BinpickApp(server, catalog, AppConfig(operator="bench", picks_first=True))
    browser = FakeBrowser(server.get_port())
    try:
        view = wait_for_views(app, 1)[0]
        ids = [a.id for a in store.pick_attempts()]
        times = []
        for k in range(repeats):
            t0 = time.perf_counter()
            view.gui.picks.open_pick(ids[(k + 1) % len(ids)])
            times.append((time.perf_counter() - t0) * 1000)
        return round(statistics.median(times), 1)
    finally:
        app.close()
        browser.close()
        server.stop()
        store.close()
