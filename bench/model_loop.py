"""``binpick bench`` section ``model``: what a retrain costs, and what it costs labelling meanwhile.

- ``epoch_24k_s``: one epoch of the retrain recipe (:func:`annotator.retrain.retrain_recipe`:
  batch 64, AdamW, flips, batch-norm re-estimated at the end of the epoch) training on 24,000
  labelled crops (quick: 6,000: ``epoch_s``), the committed default model's network
  (48 px) fine-tuned with every core; the crops are the sample scenes' candidates cut with the
  model's crop configuration and labelled from their ground truth, repeated to the count (an
  epoch's time does not depend on what the crops show). Target <= 3 min on the 2-core machine.
- ``label_to_next_idle_ms`` / ``label_to_next_retrain_ms``: the app's label hotkey -> next
  candidate drawn (server side, median, as ``app.label_to_next_ms``) on the sample scenes, with
  nothing else running, then while a retrain started from the Model tab's method trains in its
  background process (niced, one torch thread); ``retrain_slowdown`` is their ratio (target
  <= 1.2).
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

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_scenes"


def _labelled_samples(db_path: Path) -> tuple[Any, list[Any]]:
    """The sample scenes labelled from their ground truth (all but the first: the app labels
    there) into a new database at ``db_path``."""
    from annotator.factory import make_reader, make_sampler
    from model.gripper import Gripper
    from model.grippers import default_gripper_file
    from sim.ground_truth import gt_path_for
    from sim.ground_truth_labels import label_scenes, write_labels
    from store.db import LabelStore
    from store.read import find_scenes

    gripper = Gripper.load(default_gripper_file())
    paths = [p for p in find_scenes(SAMPLES) if gt_path_for(p).is_file()]
    results = label_scenes(paths, make_reader(), make_sampler(gripper), gripper)
    store = LabelStore.open(db_path)
    write_labels(store, results[1:])
    return store, results


def epoch_seconds(results: list[Any], count: int) -> dict[str, Any]:
    """One epoch of the retrain recipe over ``count`` labelled crops (module docstring)."""
    from annotator.retrain import retrain_recipe
    from model.checkpoint import load_checkpoint
    from model.crops import extract_crops
    from model.data import CropSet
    from model.inference import DEFAULT_MODEL, checkpoint_crop
    from model.train import train_stage

    loaded = load_checkpoint(DEFAULT_MODEL)
    crop = checkpoint_crop(loaded)
    crops, labels, scenes = [], [], []
    for r in results:  # a loop over scenes
        crops.append(extract_crops(r.scene, r.candidates, crop).images.astype(np.float16))
        labels.append(r.feasible_gt.astype(np.uint8))
        scenes.append(np.full(len(r.candidates), r.scene.scene_id))
    one = np.concatenate(crops)
    reps = int(np.ceil(count / len(one)))
    index = np.arange(reps * len(one))[:count] % len(one)
    copy = np.repeat(np.arange(reps), len(one))[:count]
    scene = np.char.add(np.concatenate(scenes)[index].astype(str), np.char.add("-", copy.astype(str)))
    data = CropSet(crops=one[index], scene=scene, part=np.full(count, "labelled"), label=np.concatenate(labels)[index])
    recipe = retrain_recipe(epochs=1, val_fraction=0.0)  # every crop trains
    t0 = time.perf_counter()
    result = train_stage(loaded.net, data, recipe, progress=False)
    seconds = time.perf_counter() - t0
    return {
        "epoch_crops": count,
        "epoch_train_crops": result.split["train"]["crops"],
        "epoch_24k_s" if count == 24_000 else "epoch_s": round(seconds, 1),
        "epoch_crops_per_s": round(result.split["train"]["crops"] / seconds, 1),
    }


def _label_times(view: Any, n: int) -> list[float]:
    times = []
    for _ in range(n):  # a loop over key presses
        t0 = time.perf_counter()
        view.label("infeasible")
        times.append((time.perf_counter() - t0) * 1000)
    return times


def latency_while_retraining(store: Any, results: list[Any], presses: int) -> dict[str, Any]:
    """Label-to-next idle and while a retrain runs in the background (module docstring)."""
    import viser

    from annotator.catalog import SceneEntry
    from annotator.factory import make_catalog, make_reader, make_sampler, make_scorer
    from annotator.labels import LabelBook
    from bench.fake_browser import FakeBrowser, wait_for_views
    from model.gripper import Gripper
    from model.grippers import default_gripper_file
    from viewer.app import AppConfig, BinpickApp
    from viewer.model_control import RetrainRequest

    gripper = Gripper.load(default_gripper_file())
    book = LabelBook(store)
    entries = [SceneEntry(r.path.name, path=r.path) for r in results]
    catalog = make_catalog(
        entries, gripper, book, reader=make_reader(), sampler=make_sampler(gripper), scorer=make_scorer(gripper)
    )
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = BinpickApp(server, catalog, AppConfig(operator="bench", order="scene"))
    browser = FakeBrowser(server.get_port())
    try:
        view = wait_for_views(app, 1)[0]
        deadline = time.monotonic() + 120
        while not catalog.is_loaded(1) and time.monotonic() < deadline:  # the prefetch of the next scene
            time.sleep(0.1)
        _label_times(view, 3)  # warm up
        idle = _label_times(view, presses)
        job = app.models.start_retrain(RetrainRequest(epochs=200, labels="synthetic"))
        deadline = time.monotonic() + 300
        while job.state.phase != "train" and not job.state.done and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(2.0)  # into the first epoch's steps
        busy = _label_times(view, presses)
        running = not job.state.done
        job.cancel()
        job.wait(60)
    finally:
        app.close()
        browser.close()
        server.stop()
    idle_ms, busy_ms = statistics.median(idle), statistics.median(busy)
    return {
        "label_to_next_idle_ms": round(idle_ms, 2),
        "label_to_next_retrain_ms": round(busy_ms, 2),
        "retrain_slowdown": round(busy_ms / idle_ms, 3),
        "retrain_was_training": running,
        "presses": presses,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """``{"model": {...}}`` (module docstring)."""
    with tempfile.TemporaryDirectory(prefix="binpick-bench-model-") as tmp, contextlib.redirect_stdout(sys.stderr):
        store, results = _labelled_samples(Path(tmp) / "gt.db")
        try:
            out = latency_while_retraining(store, results, presses=20 if quick else 60)
            out.update(epoch_seconds(results, 6_000 if quick else 24_000))
        finally:
            store.close()
    return {"model": out}
