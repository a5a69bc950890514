"""Pick-log records (:mod:`store.picklog`) of an evaluate-sim run's attempt rows."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sim.evaluate.arms import OWN_FOUR


def pick_records(rows: list[dict[str, Any]], scene_folder: str, model_version: str) -> list[Any]:
    """Pick-log records (:mod:`store.picklog`) of attempt rows: the 6-DoF and the 4-DoF judgement
    of each attempt (two lines sharing ``attempt``), each pointing at its state's scene file.

    The executed grasp is logged as its pose (``T_camera_gripper``: the predicted approach for
    6-DoF, straight down for 4-DoF; the simulation's candidate id kept as ``sim_candidate_id``),
    so a pick import matches it to whatever the app's sampler finds there; rows written before
    they held the grasp's centre name the candidate instead."""
    from model.approach import four_dof_poses, six_dof_poses
    from store.picklog import PickRecord, cause_for_reason, parse_record

    scenes = {(r["part"], r["heap"], r["state"]): r.get("scene_file") for r in rows if r.get("kind") == "state"}
    now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    records = []
    for r in rows:
        if r.get("kind") != "attempt":
            continue
        scene = scenes.get((r["part"], r["heap"], r["state"]))
        if scene is None:
            continue
        own4 = OWN_FOUR if f"candidate{OWN_FOUR}" in r else ""  # the 4-DoF arm tried a candidate of its own
        for arm, approach, reason, key in (("six_dof", "6dof", r["reason_six"], ""),
                                           ("four_dof", "4dof", r["reason_four"], own4)):  # fmt: skip
            if r[arm] is None:  # the arm abstained (nothing free for it): no pick to log
                continue
            centre, closing, width = r.get(f"center{key}_m"), r.get(f"closing{key}"), r.get(f"width{key}_m")
            grasp: dict[str, Any] = {"candidate_id": r[f"candidate{key}"]}
            if centre is not None and closing is not None and width:
                c, d = np.array([centre]), np.array([closing])
                pose = six_dof_poses(c, d, np.array([r["approach_v"]])) if arm == "six_dof" else four_dof_poses(c, d)
                grasp = {"T_camera_gripper": pose[0]}
            record = PickRecord(
                scene=f"{scene_folder}/{scene}", outcome="success" if r[arm] else "failure",
                **grasp, width_m=width or None,
                failure_cause=None if r[arm] else cause_for_reason(reason), time=now, model_version=model_version,
                approach=approach, attempt=f"{r['part']}-h{r['heap']:03d}-a{r['attempt']:03d}",
                cycle=f"{r['part']}-h{r['heap']:03d}",
                extra={"part": r["part"], "heap": r["heap"], "state": r["state"], "sim_reason": reason,
                       "sim_candidate_id": r[f"candidate{key}"],
                       "score": None if r.get(f"score{key}") is None else round(r[f"score{key}"], 6),
                       "approach_v_m": r["approach_v"] if arm == "six_dof" else None},
            )  # fmt: skip
            records.append(parse_record(record.to_json()))  # validated: a line the reader accepts
    return records
