"""Gripper poses for the preview and the physics hints: thin wrappers over :mod:`model.approach`.

Gripper frame (``model.approach``): origin at the grasp centre, z = approach direction (``-v``),
x = closing direction made perpendicular to z, y = z x x. Batched: K candidates, camera frame.
"""

from __future__ import annotations

import numpy as np

from model.approach import gripper_poses

#: the 4-DoF approach: straight along the camera's view axis (+z, from the camera into the scene)
VIEW_AXIS = np.array([0.0, 0.0, 1.0])


def four_dof_poses(center_m: np.ndarray, closing_m: np.ndarray) -> np.ndarray:
    """(K, 4, 4) ``T_camera_gripper`` of the grasps approached straight along the camera axis."""
    center = np.asarray(center_m, dtype=np.float64).reshape(-1, 3)
    return gripper_poses(
        center, np.asarray(closing_m, np.float64).reshape(-1, 3), -np.broadcast_to(VIEW_AXIS, center.shape)
    )


def six_dof_poses(center_m: np.ndarray, closing_m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(K, 4, 4) from the approach pose vector ``v`` (K, 3) (centre -> tip, opposite to the approach).

    Rows whose ``v`` is NaN (no prediction) fall back to the 4-DoF pose.
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    v = np.where(np.isfinite(v).all(axis=1, keepdims=True), v, -VIEW_AXIS)
    center = np.asarray(center_m, dtype=np.float64).reshape(-1, 3)
    return gripper_poses(center, np.asarray(closing_m, np.float64).reshape(-1, 3), v)
