"""A robot attempt drawn over its scene: the approach path, the points the gripper sweeps (red)
and the CNN's top alternatives; the executed gripper itself is :class:`viewer.gripper_preview.GripperPreview`."""

from __future__ import annotations

import numpy as np
import viser

from model.gripper import Gripper
from viewer.gripper_preview import finger_offset

#: the cloud points inside the gripper's swept volume
SWEPT_RGB = (255, 0, 0)
#: the path of the grasp centre and both fingertips along the approach
PATH_RGB = (255, 220, 0)
#: the jaws of the CNN's best other grasps
ALTERNATIVE_RGB = (0, 255, 160)
#: line widths in screen pixels (the same at any zoom): the approach path, the alternatives' jaws
PATH_PX, ALTERNATIVE_PX = 2.0, 4.0
#: the alternatives are drawn this much nearer the sensor than their contacts (metres), in front
#: of the surface they lie on (else the cloud's points hide most of their lines)
ALTERNATIVE_LIFT_M = 0.004


def approach_path(T_camera_gripper: np.ndarray, width_m: float, gripper: Gripper) -> np.ndarray:
    """(3, 2, 3) camera-frame segments, metres: the grasp centre's and both fingertips' paths
    from the start of the approach (``finger_depth_m + approach_length_m`` behind the grasp, along
    the gripper's -z) to the grasp pose."""
    x = finger_offset(width_m, gripper)
    back = gripper.finger_depth_m + gripper.approach_length_m
    tips = np.array([[0.0, 0.0, 0.0], [-x, 0.0, gripper.finger_depth_m], [x, 0.0, gripper.finger_depth_m]])
    starts = tips - np.array([0.0, 0.0, back])
    local = np.stack([starts, tips], axis=1)  # (3, 2, 3) gripper frame
    return local @ T_camera_gripper[:3, :3].T + T_camera_gripper[:3, 3]


class PickOverlay:
    """Owns ``{root}``: the approach path, the swept points and the alternatives of one attempt."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, root: str = "/bin/pick") -> None:
        self.api = target.scene
        self.root = root
        self.path: viser.LineSegmentsHandle | None = None
        self.swept: viser.PointCloudHandle | None = None
        self.alternatives: viser.LineSegmentsHandle | None = None
        #: the swept points drawn (M, 3), camera frame
        self.swept_points = np.zeros((0, 3), np.float32)

    def show(self, T_camera_gripper: np.ndarray, width_m: float, gripper: Gripper, swept: np.ndarray) -> None:
        """Draw the attempt's approach path and its ``swept`` (M, 3) camera-frame points in red."""
        segments = approach_path(T_camera_gripper, width_m, gripper).astype(np.float32)
        self.path = self.api.add_line_segments(
            f"{self.root}/path", segments, np.array(PATH_RGB, np.uint8), thickness=PATH_PX, thickness_units="screen"
        )
        self.swept_points = np.asarray(swept, np.float32).reshape(-1, 3)
        if self.swept is not None:
            self.swept.remove()
            self.swept = None
        if len(self.swept_points):
            size = max(gripper.finger_thickness_m / 3, 1e-3)
            self.swept = self.api.add_point_cloud(
                f"{self.root}/swept",
                points=self.swept_points,
                colors=np.array(SWEPT_RGB, np.uint8),
                point_size=size,
                point_shape="square",
                precision="float32",
                point_shading="flat",
            )

    def show_alternatives(self, segments: np.ndarray | None) -> None:
        """The alternatives' rectangles, (K, S, 2, 3) segments, camera frame, metres (None or
        empty: none drawn), moved :data:`ALTERNATIVE_LIFT_M` towards the sensor."""
        if self.alternatives is not None:
            self.alternatives.remove()
            self.alternatives = None
        if segments is not None and len(segments):
            points = np.asarray(segments, np.float64).reshape(-1, 2, 3)
            distance = np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-9)
            lifted = points * np.maximum(1.0 - ALTERNATIVE_LIFT_M / distance, 0.0)
            self.alternatives = self.api.add_line_segments(
                f"{self.root}/alternatives",
                lifted.astype(np.float32),
                np.array(ALTERNATIVE_RGB, np.uint8),
                thickness=ALTERNATIVE_PX,
                thickness_units="screen",
            )

    def hide(self) -> None:
        for handle in (self.path, self.swept, self.alternatives):
            if handle is not None:
                handle.remove()
        self.path = self.swept = self.alternatives = None
        self.swept_points = np.zeros((0, 3), np.float32)
