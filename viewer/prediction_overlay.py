"""The model's prediction for the selected candidate: its approach as a 3D arrow (and the 4-DoF one)."""

from __future__ import annotations

import numpy as np
import viser

APPROACH_RGB = (255, 140, 0)
FOUR_DOF_RGB = (150, 150, 150)


class PredictionOverlay:
    """Owns ``{root}``: arrows from the tip of the approach pose vector to the grasp centre."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, root: str = "/bin/prediction") -> None:
        self.api = target.scene
        self.root = root
        self.arrow: viser.ArrowsHandle | None = None
        self.starts = np.zeros((0, 3))

    def show_approach(self, center_m: np.ndarray, v: np.ndarray, v_four_dof: np.ndarray | None) -> None:
        """Arrows from the tip of the approach vector to the grasp centre (camera frame).

        v: (3,) the shown approach pose vector (centre -> tip); v_four_dof: (3,) the 4-DoF one, drawn
        grey for comparison (None: not drawn).
        """
        c = np.asarray(center_m, dtype=np.float64)
        starts = [c + v]
        colors: list[tuple[int, int, int]] = [APPROACH_RGB]
        if v_four_dof is not None and not np.allclose(v_four_dof, v):
            starts.append(c + v_four_dof)
            colors.append(FOUR_DOF_RGB)
        points = np.stack([np.stack([s, c]) for s in starts]).astype(np.float32)
        length = float(np.linalg.norm(v))
        self.arrow = self.api.add_arrows(
            f"{self.root}/arrows",
            points,
            np.array(colors, np.uint8),
            shaft_radius=length * 0.02,
            head_radius=length * 0.05,
            head_length=length * 0.15,
        )

        self.starts = points[:, 0].astype(np.float64)

    def hide(self) -> None:
        if self.arrow is not None:
            self.arrow.remove()
        self.arrow = None
        self.starts = np.zeros((0, 3))
