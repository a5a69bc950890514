"""Benchmarks of the label database (section ``store`` of ``binpick bench``).

A temporary file database is filled with 100,000 candidates on 250 scenes (400 each, as in the
paper's real data), one model's predictions for all of them, and 24,000 label events imported
from JSON Lines: operator ``ana`` labelled the 20,000 most uncertain candidates (as if she had
followed the queue, the slow case for it) and ``ben`` 4,000 random ones. Then:

- ``import_24k_s``: ``import_labels`` of those 24,000 events (parse, check, one transaction).
- ``label_write_ms``: median of durable ``append_label`` calls (committed, WAL fsynced).
- ``queue_50_ms``: median of ``queue("ana", "uncertain", limit=50)`` as the app calls it again and
  again; ``queue_50_cold_ms`` is its first call in a fresh process, which steps over her 20,000
  labelled candidates (later calls resume where the labelled prefix ended).

Also reported: ``label_write_normal_ms`` (the same with ``synchronous=NORMAL``, which skips the
fsync), ``disk_fsync_ms`` (a bare 4 KiB write + fdatasync in the same folder: the disk's share of
a durable commit, which varies with other I/O on the machine), ``label_write_p95_ms``, ``queue_50_random_ms``, ``queue_50_scene_ms``,
``current_labels_ms`` (overall labels of all candidates), ``stats_ms`` and the durability setting.
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.timing import times_s
from store.camera import PinholeCamera
from store.candidates import Candidates, candidate_ids, id_to_hex
from store.db.store import LabelStore
from store.scene import Scene, SceneSource, sha256_arrays

N_SCENES = 250
PER_SCENE = 400
N_ANA = 20_000
N_BEN = 4_000


def _scene(index: int) -> Scene:
    depth = np.full((4, 4), 0.5 + index * 1e-4, dtype=np.float32)
    camera = PinholeCamera(width=4, height=4, fx=100.0, fy=100.0, cx=2.0, cy=2.0)
    source = SceneSource(
        path=Path(f"/bench/scene{index:03d}.zip"), format="synthetic", content_hash=sha256_arrays(depth)
    )
    return Scene(depth=depth, valid=np.ones((4, 4), bool), camera=camera, source=source)


def _candidates(scene_id: str, rng: np.random.Generator) -> Candidates:
    n = PER_SCENE
    uv = rng.uniform(0, 1280, size=(n, 2, 2)).astype(np.float32)
    m = rng.normal(size=(n, 2, 3)).astype(np.float32)
    f = lambda lo, hi: rng.uniform(lo, hi, n).astype(np.float32)  # noqa: E731
    return Candidates(
        ids=candidate_ids(scene_id, uv),
        contacts_uv=uv,
        contacts_m=m,
        center_uv=uv.mean(axis=1),
        center_m=m.mean(axis=1),
        angle_rad=f(-np.pi / 2, np.pi / 2),
        width_m=f(0.01, 0.08),
        width_px=f(5, 80),
        finger_px=f(5, 20),
        quality=f(0, 1),
        scene_id=scene_id,
        sampler={"bench": True},
    )


def _fill(store: LabelStore, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Scenes, candidates and predictions; returns (ids, scores, scene id per candidate)."""
    ids, scene_of = [], []
    for index in range(N_SCENES):
        scene_id = store.add_scene(_scene(index))
        candidates = _candidates(scene_id, rng)
        store.add_candidates(candidates)
        ids.append(candidates.ids)
        scene_of += [scene_id] * len(candidates)
    all_ids = np.concatenate(ids)
    scores = rng.uniform(0, 1, len(all_ids))
    store.add_predictions("bench-v1", all_ids, scores, rng.normal(size=(len(all_ids), 3)))
    return all_ids, scores, scene_of


def _label_lines(ids: np.ndarray, scores: np.ndarray, scene_of: list[str], rng: np.random.Generator) -> list[str]:
    ana = np.argsort(np.abs(scores - 0.5), kind="stable")[:N_ANA]
    ben = rng.choice(len(ids), N_BEN, replace=False)
    labels = np.array(["feasible", "infeasible", "skip"])
    lines = []
    start = 1_765_000_000.0
    for k, (who, index) in enumerate([("ana", i) for i in ana] + [("ben", i) for i in ben]):
        when = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(start + 1.5 * k)) + ".000Z"
        record = {
            "candidate": id_to_hex(int(ids[index])),
            "scene_id": scene_of[index],
            "label": str(labels[rng.choice(3, p=[0.45, 0.45, 0.1])]),
            "operator": who,
            "time": when,
            "source": "human",
            "model_version": "bench-v1",
        }
        lines.append(json.dumps(record))
    return lines


def _median_ms(fn, repeats: int) -> tuple[float, list[float]]:
    """Median milliseconds of ``repeats`` calls (no warm-up) and every call's milliseconds."""
    times = [1e3 * t for t in times_s(fn, repeats)]
    return statistics.median(times), times


def _write_ms_normal(path: Path, ids: np.ndarray, repeats: int) -> float:
    """Median label write with ``synchronous=NORMAL`` on a second connection (for comparison)."""
    other = LabelStore.open(path, synchronous="NORMAL")
    try:
        targets = iter(np.resize(ids, repeats + 20).tolist())
        for _ in range(20):
            other.append_label(next(targets), "skip", "dora")
        return _median_ms(lambda: other.append_label(next(targets), "skip", "dora"), repeats)[0]
    finally:
        other.close()


def _fsync_ms(directory: Path, repeats: int) -> float:
    """Median time of writing 4 KiB in place and fdatasync-ing it: the disk's share of a durable commit."""
    probe = directory / "fsync.probe"
    fd = os.open(probe, os.O_RDWR | os.O_CREAT)
    try:
        os.write(fd, b"\0" * 4096)
        os.fsync(fd)

        def once() -> None:
            os.pwrite(fd, os.urandom(4096), 0)
            os.fdatasync(fd)

        return _median_ms(once, repeats)[0]
    finally:
        os.close(fd)


def run(quick: bool) -> dict[str, Any]:
    """Fill a temporary database and time writes, the queue and an import; see the module docstring."""
    rng = np.random.default_rng(0)
    writes, queries = (50, 20) if quick else (500, 100)
    with tempfile.TemporaryDirectory(prefix="binpick-bench-") as tmp:
        path = Path(tmp) / "bench.db"
        store = LabelStore.open(path)
        try:
            ids, scores, scene_of = _fill(store, rng)
            label_file = Path(tmp) / "labels.jsonl"
            label_file.write_text("\n".join(_label_lines(ids, scores, scene_of, rng)) + "\n")

            t0 = time.perf_counter()
            result = store.import_labels(label_file)
            import_s = time.perf_counter() - t0
            assert result.imported == N_ANA + N_BEN, result

            targets = iter(rng.choice(ids, writes + 20).tolist())
            for _ in range(20):  # warm-up: page cache, prepared statements
                store.append_label(next(targets), "feasible", "carl", model_version="bench-v1")
            write_ms, write_all = _median_ms(
                lambda: store.append_label(next(targets), "infeasible", "carl", model_version="bench-v1"), writes
            )

            normal_ms = _write_ms_normal(path, ids, writes)
            fsync_ms = _fsync_ms(Path(tmp), writes)

            queue = lambda order: store.queue("ana", order, limit=50, seed=1)  # noqa: E731
            t0 = time.perf_counter()
            first = queue("uncertain")  # a fresh store walks over ana's 20,000 labelled candidates once
            cold_ms = (time.perf_counter() - t0) * 1e3
            assert len(first) == 50 and not set(first) & set(store.current_labels(operator="ana"))
            queue_ms, _ = _median_ms(lambda: queue("uncertain"), queries)
            random_ms, _ = _median_ms(lambda: queue("random"), queries)
            scene_ms, _ = _median_ms(lambda: queue("scene"), queries)
            labels_ms, _ = _median_ms(lambda: store.current_labels(), 5)
            stats_ms, _ = _median_ms(lambda: store.stats(), 5)
            settings = store.durability()
            journal, synchronous = settings["journal_mode"], settings["synchronous"]
        finally:
            store.close()
    return {
        "store": {
            "label_write_ms": round(write_ms, 3),
            "queue_50_ms": round(queue_ms, 3),
            "import_24k_s": round(import_s, 3),
            "label_write_p95_ms": round(float(np.percentile(write_all, 95)), 3),
            "label_write_normal_ms": round(normal_ms, 3),
            "disk_fsync_ms": round(fsync_ms, 3),
            "queue_50_cold_ms": round(cold_ms, 3),
            "queue_50_random_ms": round(random_ms, 3),
            "queue_50_scene_ms": round(scene_ms, 3),
            "current_labels_ms": round(labels_ms, 1),
            "stats_ms": round(stats_ms, 1),
            "candidates": len(ids),
            "label_events": N_ANA + N_BEN,
            "durability": f"journal_mode={journal}, synchronous={synchronous}",
        }
    }


if __name__ == "__main__":
    print(json.dumps(run(quick=False), indent=1))
