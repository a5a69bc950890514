"""Approach errors of a heap state: how far the model's predicted approach, the analytic
direction and the crop-centre dot's lift are from the labelled approach (the state row's
``approach_errors``; summarised by :func:`sim.evaluate.summary.approach_error_summary`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.evaluate.arms import analytic_approach


def approach_errors(
    model: Any, gripper: Any, scene: Any, labeller: Any, candidates: Any, labels: Any, crops: Any,
    predicted: np.ndarray | None = None,
) -> dict[str, list[float]]:  # fmt: skip
    """Angles (degrees, 0.01) between the labelled approach (the most upward successful one
    perpendicular to the stroke) of every candidate that has one and the model's, the analytic
    direction's and the crop-centre dot's; ``analytic_collides``: 1 where the analytic direction
    hits something on the way in (by the ground truth), else 0. ``predicted``: (N, 3) every
    candidate's predicted approach when decoded already (else decoded here for those labelled)."""
    from model.inference import approach_for, lift_crop_dots
    from model.metrics import angle_between_deg
    from sim.labels import REASONS

    index = np.flatnonzero(labels.feasible_6dof & np.isfinite(labels.approach_v).all(axis=1))
    if len(index) == 0:
        return {"model": [], "analytic": [], "center_dot": [], "analytic_collides": []}
    L = gripper.approach_length_m
    chosen = candidates.subset(index)
    truth = labels.approach_v[index]
    if predicted is not None:  # every candidate's, decoded already
        model_v = predicted[index]
    else:
        model_v = approach_for(model, scene, candidates, index, gripper, crops=crops).vector_m
    analytic = analytic_approach(chosen, L)
    S = model.crop.size_px
    centre = np.full((len(index), 2), (S - 1) / 2.0)
    centre_v = lift_crop_dots(model, scene, chosen, centre, crops.crop_to_image[index], gripper)
    verdict = labeller.judge(chosen, analytic)
    collides = np.asarray(verdict["reason"]) == REASONS.index("collision")
    return {
        name: np.round(angle_between_deg(v, truth), 2).tolist()
        for name, v in (("model", model_v), ("analytic", analytic), ("center_dot", centre_v))
    } | {"analytic_collides": collides.astype(int).tolist()}


def view_axis_lift(dot_uv: np.ndarray, grasps: Any, camera: Any, length_m: float) -> np.ndarray:
    """A diagnostic lift of predicted dots (not METHOD.md's): the dot's offset from the grasp centre,
    taken at the centre's depth, is the tilt away from the camera's z axis (not from the viewing
    ray): v = d - sqrt(L² - |d|²) z, then made perpendicular to the stroke. A dot at the crop
    centre then means "straight down the camera axis" wherever the grasp is in the image.

    dot_uv: (K, 2) image pixels; grasps: the K candidates  ->  (K, 3) approach vectors v.
    """
    from model.approach import remove_stroke_component

    P = grasps.center_m.astype(np.float64)
    Q = camera.lift(np.asarray(dot_uv, dtype=np.float64), P[:, 2])
    d = Q - P
    d[:, 2] = 0.0
    planar = np.minimum(np.linalg.norm(d, axis=1), 0.99 * length_m)
    d *= (planar / np.maximum(np.linalg.norm(d, axis=1), 1e-12))[:, None]
    v = d.copy()
    v[:, 2] = -np.sqrt(length_m**2 - planar**2)
    return remove_stroke_component(v, grasps.closing_m, P, length_m)
