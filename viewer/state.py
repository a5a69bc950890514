"""The GUI state of one browser client, in one typed dataclass (what tests assert on)."""

from __future__ import annotations

from dataclasses import dataclass

COLOR_BY = ("label", "score")
#: the cloud's colourings: the default grey shaded by depth with a little of the rainbow (label
#: colours stand out on it), the sensor's intensity, or the full rainbow by depth
MUTED_DEPTH = "muted depth"
CLOUD_COLORS = (MUTED_DEPTH, "intensity", "depth")


@dataclass
class GuiState:
    """Everything one client has chosen; the GUI controls mirror it.

    scene_index: position in the scene list; selected: candidate index in the open scene (None
    when the scene has no candidates); camera_look_at: the world point the view last turned to.
    """

    operator: str
    scene_index: int = 0
    order: str = "uncertain"
    skip_labelled_by: str = "anyone"
    label_filter: str = "all"
    score_range: tuple[float, float] = (0.0, 1.0)
    source_filter: str = "any"
    operator_filter: str = "any"
    color_by: str = "label"
    cloud_color: str = MUTED_DEPTH
    full_resolution: bool = False
    #: draw depth far outside the guards' working volume too (off: hidden, the count in the View tab)
    show_stray: bool = False
    six_dof: bool = True
    show_gripper: bool = True
    selected: int | None = None
    shown: int = 0
    camera_look_at: tuple[float, float, float] | None = None
    status: str = ""
