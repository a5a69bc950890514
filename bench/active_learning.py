"""``binpick bench --only active-learning [--quick]``: does the model-ordered queue pay off?

The loop the app runs, simulated with the ground-truth operator (``sim/labels.py`` judging every
candidate, as ``binpick db label-from-ground-truth`` does) on synthetic heaps (``binpick synth``,
a fixed seed): a pool of heaps to label and other heaps held out. In rounds of ``step`` labels up
to ``budget``, the operator labels the next unlabelled candidates of the pool in queue order —
``uncertain`` (score nearest 0.5 under the current model, the app's default order), ``random``,
or ``uncertain-mixed`` (half of each round at random, half the most uncertain: the
random half keeps the labelled crops representative of the pool, which the most uncertain alone
are not) — then stage 1 is retrained: the committed default model fine-tuned on every label so far with
the retrain recipe (:func:`annotator.retrain.retrain_recipe`, ``epochs`` epochs, nothing held
out: the held-out heaps judge it), and its average precision on every candidate of the held-out
heaps is recorded. Each order runs with ``seeds`` seeds (shuffling, augmentation, the random
order, ties in the uncertain one).

Reported: the budget, the AP curves (mean and per seed, at 0 labels = the default model, then
after each round), and ``labels_to_reach``: the fewest labels after which the uncertain order's
mean AP reaches the random order's mean AP at the full budget (None: it never does), with
``labels_to_reach_fraction`` of the budget (the claim of Prodigy-style tools; the aim is <= 0.5);
``labels_to_reach_by_order`` (and its fractions) for each non-random order.
Not part of the default ``binpick bench`` run (three orders: about twenty minutes here; quick: about ten).
"""

from __future__ import annotations

import contextlib
import copy
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from store.errors import ConfigError

#: ``uncertain``: the app's queue (score nearest 0.5 first) over the whole pool; ``random``; and
#: ``uncertain-mixed``: :data:`RANDOM_SHARE` of each round drawn at random, the rest the most uncertain
ORDERS = ("uncertain", "random", "uncertain-mixed")
#: the random share of a round in the ``uncertain-mixed`` order
RANDOM_SHARE = 0.5


@dataclass(frozen=True)
class LoopSize:
    """pool / held_out: heaps per part of the pool and of the held-out set; parts: which parts;
    budget, step: labels in all and per round; epochs: of each retrain; seeds: per order."""

    parts: tuple[str, ...] = ("tee", "bracket", "flange", "channel")
    pool: int = 3
    held_out: int = 2
    budget: int = 1200
    step: int = 200
    epochs: int = 2
    seeds: int = 3
    seed: int = 2026

    def __post_init__(self) -> None:
        if self.step < 1 or self.budget < self.step or self.seeds < 1 or self.epochs < 1:
            raise ConfigError(f"active-learning size {self}: need 1 <= step <= budget, seeds >= 1, epochs >= 1")


QUICK = LoopSize(pool=2, held_out=1, budget=600, step=100, epochs=2, seeds=3)


@dataclass(frozen=True, eq=False)
class Crops:
    """crops: (N, 1, S, S) float16 cut with the default model's crop configuration; label: (N,)
    uint8 ground truth (1 feasible); scene: (N,) str scene ids."""

    crops: np.ndarray
    label: np.ndarray
    scene: np.ndarray


def make_heaps(folder: Path, size: LoopSize, start_index: int, per_part: int) -> list[Path]:
    """``per_part`` synthetic heaps of each part, indices from ``start_index``: the scenes
    ``binpick synth --seed SEED --start-index START --scenes PER_PART --part PARTS`` writes (its
    default bin, heap, camera and view), made here with :mod:`sim.synth`."""
    from sim.bin import STANDARD_BIN
    from sim.camera import ENSENSO_N35_150457
    from sim.heap import HeapConfig
    from sim.synth import SynthJob, ViewConfig, part_seed, run_jobs

    folder.mkdir(parents=True, exist_ok=True)
    camera, heap, view = ENSENSO_N35_150457, HeapConfig(), ViewConfig()  # binpick synth's defaults
    jobs = [
        SynthJob(
            part, "m", STANDARD_BIN, heap, camera, view, part_seed(size.seed, part), i, folder / f"{part}-{i:05d}.tif"
        )
        for part in size.parts
        for i in range(start_index, start_index + per_part)
    ]
    with contextlib.redirect_stdout(sys.stderr):
        run_jobs(jobs, workers=1, progress=False)
    return sorted(job.path for job in jobs)


def labelled_crops(paths: list[Path]) -> Crops:
    """Every candidate of the heaps (the app's sampler), judged by the ground truth, cut as crops."""
    from annotator.factory import make_reader, make_sampler
    from model.crops import extract_crops
    from model.gripper import Gripper
    from model.grippers import default_gripper_file
    from model.inference import DEFAULT_MODEL, load_model
    from sim.ground_truth_labels import label_scenes

    gripper = Gripper.load(default_gripper_file())
    crop = load_model(DEFAULT_MODEL).crop
    results = label_scenes(paths, make_reader(), make_sampler(gripper), gripper)
    crops = [extract_crops(r.scene, r.candidates, crop).images.astype(np.float16) for r in results]
    return Crops(
        crops=np.concatenate(crops),
        label=np.concatenate([r.feasible_gt.astype(np.uint8) for r in results]),
        scene=np.concatenate([np.full(len(r.candidates), r.scene.scene_id) for r in results]),
    )


def _ap(net: Any, data: Crops) -> float:
    import torch

    from model.metrics import quality_metrics
    from model.validation import predict_batched

    scores = predict_batched(net, data.crops, 1, torch.device("cpu"))
    return float(quality_metrics(scores, data.label)["average_precision"])


def next_labels(
    order: str, scores: np.ndarray | None, free: np.ndarray, k: int, rng: np.random.Generator
) -> np.ndarray:
    """Indices of the next ``k`` candidates among ``free`` (indices) to label in ``order`` (:data:`ORDERS`).

    scores: (N,) current model's scores of the whole pool (the uncertain orders only); ties and the
    random order (and share) are broken by ``rng``.
    """
    shuffled = free[rng.permutation(len(free))]
    if order == "random":
        return shuffled[:k]
    if order not in ORDERS:
        raise ConfigError(f"active-learning: unknown order {order!r}; choose one of {', '.join(ORDERS)}")
    assert scores is not None
    drawn = round(RANDOM_SHARE * k) if order == "uncertain-mixed" else 0
    rest = shuffled[drawn:]
    return np.concatenate([shuffled[:drawn], rest[np.argsort(np.abs(scores[rest] - 0.5), kind="stable")[: k - drawn]]])


def run_order(order: str, seed: int, pool: Crops, held_out: Crops, size: LoopSize, parent: Any) -> list[float]:
    """Held-out AP at 0 labels and after each round of ``order`` with ``seed`` (module docstring)."""
    import torch

    from annotator.retrain import retrain_recipe
    from model.data import CropSet
    from model.train import train_stage
    from model.validation import predict_batched

    rng = np.random.default_rng(seed)
    recipe = retrain_recipe(epochs=size.epochs, val_fraction=0.0, seed=seed)
    labelled = np.zeros(len(pool.label), bool)
    net = parent
    curve = [_ap(parent, held_out)]
    while labelled.sum() < size.budget:
        free = np.flatnonzero(~labelled)
        scores = predict_batched(net, pool.crops, 1, torch.device("cpu")) if order != "random" else None
        k = min(size.step, size.budget - int(labelled.sum()))
        labelled[next_labels(order, scores, free, k, rng)] = True
        net = copy.deepcopy(parent)  # each round fine-tunes the default model on every label so far
        rows = np.flatnonzero(labelled)
        data = CropSet(
            crops=pool.crops[rows], scene=pool.scene[rows], part=np.full(len(rows), "labelled"), label=pool.label[rows]
        )
        train_stage(net, data, recipe, progress=False)
        curve.append(_ap(net, held_out))
    return curve


def labels_to_reach(labels: list[int], uncertain: np.ndarray, target: float) -> int | None:
    """The fewest labels after which the ``uncertain`` mean curve reaches ``target`` (None: never)."""
    hits = np.flatnonzero(uncertain >= target)
    return int(labels[hits[0]]) if hits.size else None


def run_loop(size: LoopSize, workdir: Path) -> dict[str, Any]:
    """The whole benchmark at ``size`` (module docstring), heaps written under ``workdir``."""
    from model.checkpoint import load_checkpoint
    from model.inference import DEFAULT_MODEL

    t0 = time.perf_counter()
    pool = labelled_crops(make_heaps(workdir, size, 0, size.pool))
    held_out = labelled_crops(make_heaps(workdir, size, size.pool, size.held_out))
    if len(pool.label) < size.budget:
        raise ConfigError(f"active-learning: the pool holds {len(pool.label)} candidates, fewer than the budget")
    t1 = time.perf_counter()
    parent = load_checkpoint(DEFAULT_MODEL).net
    curves = {o: [run_order(o, size.seed + s, pool, held_out, size, parent) for s in range(size.seeds)] for o in ORDERS}
    steps = len(curves["random"][0])
    labels = [min(i * size.step, size.budget) for i in range(steps)]
    mean = {o: np.mean(np.array(c), axis=0) for o, c in curves.items()}
    target = float(mean["random"][-1])
    reach = {o: labels_to_reach(labels, mean[o], target) for o in ORDERS if o != "random"}
    return {
        "size": asdict(size),
        "pool": {"candidates": len(pool.label), "feasible": int(pool.label.sum()), "scenes": len(set(pool.scene))},
        "held_out": {
            "candidates": len(held_out.label),
            "feasible": int(held_out.label.sum()),
            "scenes": len(set(held_out.scene)),
        },
        "labels": labels,
        "ap_mean": {o: [round(float(v), 4) for v in m] for o, m in mean.items()},
        "ap_per_seed": {o: [[round(v, 4) for v in c] for c in cs] for o, cs in curves.items()},
        "random_full_budget_ap": round(target, 4),
        "labels_to_reach": reach["uncertain"],
        "labels_to_reach_fraction": _fraction(reach["uncertain"], size.budget),
        "labels_to_reach_by_order": reach,
        "labels_to_reach_fraction_by_order": {o: _fraction(r, size.budget) for o, r in reach.items()},
        "seconds": {"data": round(t1 - t0, 1), "loop": round(time.perf_counter() - t1, 1)},
    }


def _fraction(labels: int | None, budget: int) -> float | None:
    return None if labels is None else round(labels / budget, 3)


def run(quick: bool = False) -> dict[str, Any]:
    """``{"active_learning": {...}}`` (module docstring)."""
    with tempfile.TemporaryDirectory(prefix="binpick-bench-al-") as tmp:
        return {"active_learning": run_loop(QUICK if quick else LoopSize(), Path(tmp))}
