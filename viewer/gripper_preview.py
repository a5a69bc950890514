"""The gripper at a candidate's pose: trimesh boxes built from the Gripper's dimensions."""

from __future__ import annotations

import numpy as np
import trimesh
import viser

from annotator.physics import pre_grasp_opening
from model.gripper import Gripper
from viewer.frames import wxyz_position

FINGER_RGB = (150, 170, 210)
PALM_RGB = (110, 120, 150)
#: see-through enough that the magenta selection inside the fingers reads through them
OPACITY = 0.35
PALM_DEPTH_M = 0.015


def finger_mesh(gripper: Gripper) -> trimesh.Trimesh:
    """One finger in its own frame: centred, x = thickness, y = jaw width, z = 2 x finger depth."""
    mesh = trimesh.creation.box(
        extents=(gripper.finger_thickness_m, gripper.finger_width_m, 2 * gripper.finger_depth_m)
    )
    return mesh


def palm_mesh(gripper: Gripper) -> trimesh.Trimesh:
    """The palm behind the fingers, plus a wrist cylinder running back along the approach."""
    palm = trimesh.creation.box(extents=(gripper.palm_width_m, 1.6 * gripper.finger_width_m, PALM_DEPTH_M))
    palm.apply_translation((0.0, 0.0, -gripper.finger_depth_m - PALM_DEPTH_M / 2))
    wrist_len = gripper.approach_length_m / 2
    wrist = trimesh.creation.cylinder(radius=gripper.finger_width_m, height=wrist_len, sections=24)
    wrist.apply_translation((0.0, 0.0, -gripper.finger_depth_m - PALM_DEPTH_M - wrist_len / 2))
    return trimesh.util.concatenate([palm, wrist])


def finger_offset(width_m: float, gripper: Gripper) -> float:
    """x of each finger's centre (±) when the jaws stand open for a grasp of ``width_m``."""
    return pre_grasp_opening(width_m, gripper) / 2 + gripper.finger_thickness_m / 2


class GripperPreview:
    """Owns ``{root}``: the gripper frame with its fingers and palm."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, gripper: Gripper, root: str = "/bin/gripper"):
        self.api = target.scene
        self.gripper = gripper
        self.root = root
        self.frame = self.api.add_frame(root, show_axes=False, visible=False)
        self.left = self._add(f"{root}/left", finger_mesh(gripper), FINGER_RGB)
        self.right = self._add(f"{root}/right", finger_mesh(gripper), FINGER_RGB)
        self.palm = self._add(f"{root}/palm", palm_mesh(gripper), PALM_RGB)
        self.T_camera_gripper: np.ndarray | None = None

    def _add(self, name: str, mesh: trimesh.Trimesh, color: tuple[int, int, int]) -> viser.MeshHandle:
        """A trimesh mesh, see-through so the grasp rectangle under it stays visible."""
        return self.api.add_mesh_simple(
            name, np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32), color=color, opacity=OPACITY
        )

    def show(self, T_camera_gripper: np.ndarray, width_m: float) -> None:
        """Place the gripper at ``T_camera_gripper`` (4, 4), jaws open for ``width_m``."""
        wxyz, position = wxyz_position(T_camera_gripper)
        x = finger_offset(width_m, self.gripper)
        self.frame.wxyz, self.frame.position = wxyz, position
        self.left.position = (-x, 0.0, 0.0)
        self.right.position = (x, 0.0, 0.0)
        self.frame.visible = True
        self.T_camera_gripper = np.asarray(T_camera_gripper)

    def hide(self) -> None:
        self.frame.visible = False

    def remove(self) -> None:
        self.hide()
        self.frame.remove()
