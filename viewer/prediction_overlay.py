"""The model's prediction for the selected candidate: its approach as a 3D arrow (and the 4-DoF one)."""

from __future__ import annotations

import numpy as np
import viser

APPROACH_RGB = (255, 140, 0)
FOUR_DOF_RGB = (150, 150, 150)
#: the arrows stop this fraction of the approach vector short of the grasp centre, so their heads
#: never cover the selected rectangle
ARROW_GAP = 0.2


class PredictionOverlay:
    """Owns ``{root}``: arrows from the tip of the approach pose vector towards the grasp centre
    (stopping :data:`ARROW_GAP` of the way short of it). Made once; a new selection moves them."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, root: str = "/bin/prediction") -> None:
        self.api = target.scene
        self.root = root
        self.arrow: viser.ArrowsHandle | None = None
        self.starts = np.zeros((0, 3))

    def show_approach(self, center_m: np.ndarray, v: np.ndarray, v_four_dof: np.ndarray | None) -> None:
        """Arrows from the tip of the approach vector towards the grasp centre (camera frame).

        center_m: (3,) metres; v: (3,) the shown approach pose vector (centre -> tip); v_four_dof:
        (3,) the 4-DoF one, drawn grey for comparison (None: not drawn).
        """
        c = np.asarray(center_m, dtype=np.float64)
        vectors = [np.asarray(v, np.float64)]
        colors: list[tuple[int, int, int]] = [APPROACH_RGB]
        if v_four_dof is not None and not np.allclose(v_four_dof, v):
            vectors.append(np.asarray(v_four_dof, np.float64))
            colors.append(FOUR_DOF_RGB)
        tips = c + np.stack(vectors)  # (K, 3)
        ends = c + ARROW_GAP * np.stack(vectors)
        points = np.stack([tips, ends], axis=1).astype(np.float32)  # (K, 2, 3)
        length = float(np.linalg.norm(v))
        sizes = {"shaft_radius": length * 0.02, "head_radius": length * 0.05, "head_length": length * 0.15}
        rgb = np.array(colors, np.uint8)
        if self.arrow is None:
            self.arrow = self.api.add_arrows(f"{self.root}/arrows", points, rgb, **sizes)
        else:
            self.arrow.points, self.arrow.colors = points, rgb
            for name, value in sizes.items():
                setattr(self.arrow, name, value)
            self.arrow.visible = True
        self.starts = tips

    def hide(self) -> None:
        if self.arrow is not None:
            self.arrow.visible = False
        self.starts = np.zeros((0, 3))
