"""The arms judged on every attempt and the order each tries a state's candidates in.

The model's arms (:data:`MODEL_ARMS`) try its candidates best score first; with the collision
check, the candidates whose gripper on the arm's approach hits something seen in the depth go
last (:func:`model_orders`). The baselines (:data:`BASELINES`) need no network and approach
perpendicular to the stroke, as upward as possible (:func:`analytic_approach`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.evaluate.config import EvaluateConfig

#: with ``turn_approach``: how many of a state's best-scored candidates get their approach turned
TURN_TOP = 40
#: arms judged on every attempt: the model's pick (two approaches) and the baselines
BASELINES = ("random", "topmost", "analytic")
#: the model's arms: 6-DoF; 4-DoF on its own order (with the check: the candidates free straight down
#: first); 4-DoF on the 6-DoF arm's very grasp, straight down (the paper's baseline)
MODEL_ARMS = ("six_dof", "four_dof", "four_dof_same")
ARMS = (*MODEL_ARMS, *BASELINES)
#: the suffix of an attempt row's fields that describe the 4-DoF arm's own candidate (``candidate_four``, ...)
OWN_FOUR = "_four"


@dataclass(frozen=True)
class Grasp:
    """One candidate as an attempt row records it: hex id, score (0-1), width (m), centre (m,
    camera frame, 7 decimals) and closing direction (unit, camera frame, 7 decimals)."""

    candidate: str
    score: float
    width_m: float
    center_m: list[float]
    closing: list[float]


def grasp_of(candidates: Any, scores: np.ndarray, k: int) -> Grasp:
    """Candidate ``k`` of ``candidates`` (scored ``scores``, (N,)) as an attempt row records it."""
    from store.candidates import id_to_hex

    return Grasp(
        candidate=str(id_to_hex(int(candidates.ids[k]))), score=float(scores[k]), width_m=float(candidates.width_m[k]),
        center_m=np.round(candidates.center_m[k].astype(np.float64), 7).tolist(),
        closing=np.round(candidates.closing_m[k], 7).tolist(),
    )  # fmt: skip


def analytic_approach(candidates: Any, length_m: float) -> np.ndarray:
    """(N, 3) approach vectors from the depth alone: perpendicular to each stroke and as close to
    straight back up the camera axis as that allows (``v = [0, 0, -L]`` minus its stroke component)."""
    from model.approach import four_dof_approach, remove_stroke_component

    n = len(candidates)
    return remove_stroke_component(
        four_dof_approach(n, length_m), candidates.closing_m, candidates.center_m.astype(np.float64), length_m
    )


def baseline_order(name: str, candidates: Any, rng: np.random.Generator) -> np.ndarray:
    """The order a baseline tries the candidates of one state in (best first)."""
    n = len(candidates)
    if name == "random":
        return rng.permutation(n)
    if name == "topmost":
        return np.argsort(candidates.center_m[:, 2], kind="stable")
    if name == "analytic":
        return np.argsort(-candidates.quality, kind="stable")
    raise ValueError(f"unknown baseline {name!r}")


def model_orders(
    config: EvaluateConfig, gripper: Any, scene: Any, candidates: Any, scores: np.ndarray, predicted: np.ndarray | None,
    row: Any,
) -> dict[str, Any]:  # fmt: skip
    """The order each arm of the model tries the candidates in: ``six_order`` / ``four_order``
    (K,) indices, best score first; with ``collision_check`` (``predicted``: (N, 3) every
    candidate's predicted approach vector) the candidates whose gripper hits something seen in
    the depth on that arm's approach (the predicted one / straight down) go after the others,
    ``approach_v`` (N, 3) is the approach the 6-DoF arm uses (turned with ``turn_approach``;
    straight down with ``vertical_fallback`` where the predicted one hits something seen and
    straight down does not: ``vertical`` (N,) bool), ``free`` {"six", "four"}: how many
    candidates at the head of each order the check finds free (None without the check), and the
    state row (:class:`sim.evaluate.rows.StateRow`) counts them (``observed_free``); with
    ``min_score`` only those scored at least that count as free (the head of each order still:
    the free ones go best score first), and the row says so (``confident_free``)."""
    order = np.argsort(-scores, kind="stable")
    if predicted is None:
        return {"six_order": order, "four_order": order, "approach_v": None, "vertical": None, "free": None}
    from model.approach import four_dof_approach, gripper_poses
    from model.collision import blocked_only_on_first, free_first, observed_hits

    check = config.check
    v6 = predicted
    v4 = four_dof_approach(len(candidates), gripper.approach_length_m)
    centre = candidates.center_m.astype(np.float64)
    point_map = scene.point_map()
    hits = {
        arm: observed_hits(point_map, scene.camera, gripper_poses(centre, candidates.closing_m, v),
                           candidates.width_m, gripper, check)
        for arm, v in (("six", v6), ("four", v4))
    }  # fmt: skip
    if config.turn_approach:
        from model.collision import turn_until_free

        top = order[:TURN_TOP]
        turned, hits_turned = turn_until_free(point_map, scene.camera, centre[top], candidates.closing_m[top],
                                              v6[top], candidates.width_m[top], gripper, check)  # fmt: skip
        row.turned = int((np.linalg.norm(turned - v6[top], axis=1) > 1e-9).sum())
        v6 = v6.copy()
        v6[top], hits["six"][top] = turned, hits_turned
    vertical = np.zeros(len(candidates), bool)
    if config.vertical_fallback:
        vertical = blocked_only_on_first(hits["six"], hits["four"], check)
        v6 = np.where(vertical[:, None], v4, v6)
        hits["six"] = np.where(vertical, hits["four"], hits["six"])
        row.vertical_fallback = int(vertical.sum())
    free = {arm: h <= check.max_hits for arm, h in hits.items()}
    row.observed_free = {arm: int(f.sum()) for arm, f in free.items()}
    if config.min_score is not None:
        free = {arm: f & (scores >= config.min_score) for arm, f in free.items()}
        row.confident_free = {arm: int(f.sum()) for arm, f in free.items()}
    return {
        "six_order": free_first(order, hits["six"], check),
        "four_order": free_first(order, hits["four"], check),
        "approach_v": v6,
        "vertical": vertical,
        "free": {arm: int(f.sum()) for arm, f in free.items()},
    }
