"""Candidates as grasp rectangles in 3D at their contact depth, coloured by label or by score."""

from __future__ import annotations

import numpy as np
import viser

from annotator.queue import DISPUTED, FEASIBLE, INFEASIBLE, NONE, SKIP
from store.candidates import Candidates
from viewer.frames import hex_color, score_colors

LABEL_COLORS: dict[int, tuple[int, int, int]] = {
    NONE: (235, 235, 235),
    FEASIBLE: (40, 200, 80),
    INFEASIBLE: (230, 50, 50),
    SKIP: (250, 180, 30),
    DISPUTED: (150, 80, 230),
}
#: LABEL_COLORS as a lookup table indexed by label code
LABEL_COLOR_TABLE = np.array([LABEL_COLORS[k] for k in sorted(LABEL_COLORS)], np.uint8)
#: the same on a grey cloud (intensity, muted depth): unlabelled in cyan
UNLABELLED_ON_GREY = (0, 200, 255)
LABEL_COLOR_TABLE_ON_GREY = LABEL_COLOR_TABLE.copy()
LABEL_COLOR_TABLE_ON_GREY[NONE] = UNLABELLED_ON_GREY
LABEL_NAMES = {NONE: "unlabelled", FEASIBLE: "feasible", INFEASIBLE: "infeasible", SKIP: "skip", DISPUTED: "disputed"}
HIGHLIGHT = (255, 0, 255)
#: line widths in screen pixels (the same at any zoom): a rectangle's jaws, its sides, the selection
JAW_PX, SIDE_PX, HIGHLIGHT_PX = 3.0, 1.5, 5.0
#: the marker drawn over everything at the selected candidate (a label: the one scene node viser
#: 1.1.1 draws without a depth test), so no gripper, arrow or part ever hides where the selection is
SELECTION_MARKER = "▼"


def rectangle_segments(candidates: Candidates, jaw_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Jaws and sides of each grasp rectangle, camera frame.

    jaw_m: the jaw (finger) width, metres. Returns jaws (N, 2, 2, 3) (two segments per candidate,
    one through each contact, perpendicular to the closing direction and to the view ray) and
    sides (N, 2, 2, 3) joining the jaw ends, all in metres.
    """
    c = candidates.contacts_m.astype(np.float64)
    closing = candidates.closing_m
    ray = candidates.center_m.astype(np.float64)
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-12)
    ray[~np.isfinite(ray).all(axis=1)] = (0.0, 0.0, 1.0)
    jaw = np.cross(ray, closing)
    jaw /= np.maximum(np.linalg.norm(jaw, axis=1, keepdims=True), 1e-12)
    half = (jaw_m / 2) * jaw[:, None, :]  # (N, 1, 3)
    ends = np.stack([c - half, c + half], axis=2)  # (N, contact, end, 3)
    sides = ends.transpose(0, 2, 1, 3)  # (N, end, contact, 3)
    return ends, sides


class CandidateOverlay:
    """Owns ``{root}``: every shown candidate's rectangle and the highlighted selection.

    The selection is its rectangle in magenta (drawn in the scene, so in front of what is behind
    it) and :data:`SELECTION_MARKER` just above its centre, drawn on top of everything.
    """

    def __init__(self, target: viser.ViserServer | viser.ClientHandle, root: str = "/bin/candidates") -> None:
        self.api = target.scene
        self.root = root
        self.jaws: viser.LineSegmentsHandle | None = None
        self.sides: viser.LineSegmentsHandle | None = None
        self.highlight: viser.LineSegmentsHandle | None = None
        self.marker: viser.LabelHandle | None = None
        self.shown = np.zeros(0, np.int64)
        self._centres = np.zeros((0, 3))
        self._jaw_segments = np.zeros((0, 2, 2, 3))
        self._side_segments = np.zeros((0, 2, 2, 3))
        #: the indices whose geometry the jaws and sides nodes carry (None: not drawn yet)
        self._drawn: np.ndarray | None = None

    def set_candidates(self, candidates: Candidates, jaw_m: float) -> None:
        """Precompute the rectangles of a scene's candidates (drawn by :meth:`draw`)."""
        self._jaw_segments, self._side_segments = rectangle_segments(candidates, jaw_m)
        self._centres = candidates.center_m.astype(np.float64)
        self._drawn = None  # the next draw sends the new scene's geometry

    def colors(self, codes: np.ndarray, scores: np.ndarray, color_by: str, cloud_color: str = "depth") -> np.ndarray:
        """(N, 3) uint8 colour per candidate: by current label code or by score. On a grey cloud
        (intensity, muted depth) unlabelled candidates are cyan (white would vanish there)."""
        if color_by == "score":
            return score_colors(scores)
        table = LABEL_COLOR_TABLE if cloud_color == "depth" else LABEL_COLOR_TABLE_ON_GREY
        return table[np.clip(codes, 0, len(table) - 1)]

    def draw(self, shown: np.ndarray, colors: np.ndarray) -> None:
        """Draw the candidates ``shown`` (K,) int64 indices with ``colors`` (N, 3) uint8.

        When the same candidates are drawn already (a label changed, the filters did not), only
        their colours are sent (nothing at all when those did not change either).
        """
        self.shown = shown = np.asarray(shown, dtype=np.int64)
        k = len(shown)
        if k == 0:
            self.clear_rectangles()
            return
        col = colors[shown].astype(np.uint8)
        jaw_colors = np.broadcast_to(col[:, None, None, :], (k, 2, 2, 3)).reshape(-1, 2, 3)
        side_colors = (jaw_colors.astype(np.float32) * 0.6).astype(np.uint8)
        same = self._drawn is not None and np.array_equal(shown, self._drawn)
        if same and self.jaws is not None and self.sides is not None:
            self.jaws.colors = jaw_colors
            self.sides.colors = side_colors
            return
        self._drawn = shown
        jaws = self._jaw_segments[shown].reshape(-1, 2, 3)
        sides = self._side_segments[shown].reshape(-1, 2, 3)
        self.jaws = self.api.add_line_segments(
            f"{self.root}/jaws", jaws, jaw_colors, thickness=JAW_PX, thickness_units="screen"
        )
        self.sides = self.api.add_line_segments(
            f"{self.root}/sides", sides, side_colors, thickness=SIDE_PX, thickness_units="screen"
        )

    def clear_rectangles(self) -> None:
        for handle in (self.jaws, self.sides):
            if handle is not None:
                handle.remove()
        self.jaws = self.sides = None
        self._drawn = None

    def select(self, index: int | None) -> None:
        """Highlight candidate ``index`` (None: no highlight).

        The highlight and the marker are made once and then moved: a new selection sends the four
        segments' points and the marker's position, nothing else.
        """
        if index is None:
            for handle in (self.highlight, self.marker):
                if handle is not None:
                    handle.visible = False
            return
        segs = np.concatenate([self._jaw_segments[index], self._side_segments[index]]).astype(np.float32)  # (4, 2, 3)
        if self.highlight is None:
            self.highlight = self.api.add_line_segments(
                f"{self.root}/selected",
                segs,
                np.array(HIGHLIGHT, np.uint8),
                thickness=HIGHLIGHT_PX,
                thickness_units="screen",
            )
        else:
            self.highlight.points = segs
            self.highlight.visible = True
        centre = self._centres[index]
        if self.marker is None:
            self.marker = self.api.add_label(
                f"{self.root}/selected_marker",
                SELECTION_MARKER,
                position=centre,
                depth_test=False,
                anchor="bottom-center",
                font_screen_scale=1.4,
            )
        else:
            self.marker.position = centre
            self.marker.visible = True

    def remove(self) -> None:
        self.clear_rectangles()
        for handle in (self.highlight, self.marker):
            if handle is not None:
                handle.remove()
        self.highlight = self.marker = None


def legend_markdown(color_by: str, counts: dict[str, int] | None = None, cloud_color: str = "depth") -> str:
    """The legend for the current colouring, as markdown with coloured squares."""
    if color_by == "score":
        stops = [(0.0, "0"), (0.25, ""), (0.5, "0.5"), (0.75, ""), (1.0, "1")]
        swatches = " ".join(
            f'<span style="color:{hex_color(score_colors(np.array([v]))[0])}">■</span>{t}' for v, t in stops
        )
        return f"**score** {swatches}"
    counts = counts or {}
    parts = []
    for code, name in LABEL_NAMES.items():
        n = counts.get(name)
        suffix = f" {n}" if n is not None else ""
        color = UNLABELLED_ON_GREY if (code == NONE and cloud_color != "depth") else LABEL_COLORS[code]
        parts.append(f'<span style="color:{hex_color(color)}">■</span> {name}{suffix}')
    parts.append(f'<span style="color:{hex_color(HIGHLIGHT)}">■</span> selected')
    return " · ".join(parts)
