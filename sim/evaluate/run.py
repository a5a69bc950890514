"""A whole evaluate-sim run: every part's held-out heaps emptied (in processes), the rows file
appended and resumed, the pick log written, the per-part summary returned."""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from model.gripper import Gripper
from sim.evaluate.config import EvaluateConfig
from sim.evaluate.heap_run import evaluate_heap
from sim.evaluate.picklog import pick_records
from sim.evaluate.rows import ConfigRow, read_rows
from sim.evaluate.summary import summarise
from store.errors import ConfigError


def _resumed_rows(rows_path: Path, header: dict[str, Any]) -> list[dict[str, Any]]:
    """The rows of the heaps finished in ``rows_path`` (whose config row must be ``header``)."""
    old = read_rows(rows_path)
    first = next((r for r in old if r.get("kind") == "config"), None)
    if first is not None and first != header:
        differ = sorted(k for k in set(first) | set(header) if first.get(k) != header.get(k))
        raise ConfigError(
            f"{rows_path}: written by a run with other settings ({', '.join(differ)}); give a new --rows file"
        )
    done = {(r["part"], r["heap"]) for r in old if r.get("kind") == "heap"}
    return [r for r in old if r.get("kind") != "config" and (r.get("part"), r.get("heap")) in done]


def evaluate(
    config: EvaluateConfig,
    gripper: Gripper,
    model_path: Path | str | None = None,
    progress: bool = True,
    rows_path: Path | None = None,
    pick_log: Path | None = None,
) -> dict[str, Any]:
    """Run the experiment; returns ``{"per_part": ..., "config": ..., "model": ..., "seconds": ...}``.

    Heaps run interleaved over the parts (heap 0 of every part, then heap 1, ...). With
    ``rows_path`` every heap's rows are appended there as it finishes, and heaps already there are
    not run again (resume). With ``pick_log`` every attempt is appended there as pick-log lines and
    every state's scene is written to ``<log stem>_scenes/`` beside it.
    """
    from tqdm import tqdm

    from sim.parts import get_part
    from store.picklog import append_pick_lines

    wide = {name: get_part(name).wide for name in config.parts}
    path = None if model_path is None else str(model_path)
    header = ConfigRow.from_dict(
        {"kind": "config", **config.run_key(), "model": path or "model/default", "gripper": gripper.name}
    ).to_dict()
    rows: list[dict[str, Any]] = []
    if rows_path is not None and rows_path.exists():
        rows = _resumed_rows(rows_path, header)
    elif rows_path is not None:
        rows_path.parent.mkdir(parents=True, exist_ok=True)
        rows_path.write_text(json.dumps(header) + "\n")
    done = {(r["part"], r["heap"]) for r in rows if r.get("kind") == "heap"}
    jobs = [(name, i, h) for h in range(config.heaps) for i, name in enumerate(config.parts) if (name, h) not in done]
    scene_dir = None
    if pick_log is not None:
        scene_dir = pick_log.parent / f"{pick_log.stem}_scenes"
        scene_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    bar = tqdm(total=len(jobs), desc="evaluate-sim heaps", disable=not progress)

    def keep(new_rows: list[dict[str, Any]]) -> None:
        rows.extend(new_rows)
        if rows_path is not None:
            with rows_path.open("a", encoding="utf-8") as out:
                out.write("".join(json.dumps({**r, "wide": wide[r["part"]]}) + "\n" for r in new_rows))
        if pick_log is not None:
            append_pick_lines(pick_log, pick_records(new_rows, scene_dir.name if scene_dir else "", path or "default"))
        bar.update(1)

    try:
        if config.workers == 1:
            for name, i, h in jobs:
                keep(evaluate_heap(name, i, h, config, path, gripper, scene_dir))
        else:
            with ProcessPoolExecutor(max_workers=config.workers) as pool:
                futures = [
                    pool.submit(evaluate_heap, name, i, h, config, path, gripper, scene_dir) for name, i, h in jobs
                ]
                for future in futures:
                    keep(future.result())
    finally:
        bar.close()
    return {
        "per_part": summarise(rows, wide, config.bootstrap),
        "config": config.to_dict(),
        "model": path or "model/default",
        "gripper": gripper.name,
        "seconds": round(time.perf_counter() - started, 1),
        "resumed_heaps": len(done),
    }
