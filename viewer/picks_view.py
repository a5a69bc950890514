"""The Picks tab of one client: the robot's attempts, filtered, and the open one drawn on its scene.

Opening an attempt opens its scene and selects its candidate (so F / X / S label it as usual);
the gripper stands at the executed pose (the logged one, else the candidate's pose for the
attempt's approach mode), with the approach path, the cloud points inside the fingers' swept
volume in red (:meth:`annotator.grasps.SceneGrasps.swept_points`) and, on request, the CNN's best
other grasps. The operator sets or corrects the cause (the robot's label follows) and writes a
note. Every callback is one line calling a method here; tests call the same methods.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from store.db import PickAttempt
from store.errors import BinpickError
from store.picklog import CAUSES
from viewer import markup
from viewer.candidate_overlay import rectangle_segments

if TYPE_CHECKING:
    import viser

    from viewer.protocols import LabellingView

ANY = "any"
NO_ATTEMPT = "(choose an attempt)"
NO_CAUSE = "none"
#: how many of the CNN's best other grasps the alternatives toggle shows
ALTERNATIVES = 5
#: the most attempts the list holds (the newest passing the filters; the filters narrow it)
LIST_MAX = 300


def attempt_option(a: PickAttempt) -> str:
    """The attempt's line in the list: ``#12 ✗ collision · 6dof · 2026-12-16T09:00:00``."""
    what = "success" if a.success else (a.failure_cause or "failure")
    return f"#{a.id} {'✓' if a.success else '✗'} {what} · {a.approach} · {a.created_at[:19]}"


def log_line_table(line: int | None, fields: dict[str, object]) -> str:
    """The log line's other fields as a two-column markdown table (field, value; nested values as
    compact JSON), headed by the line number; ``outcome`` is left out (the first line shows it)."""
    rows = [f"| log line {line} | |", "|---|---|"]
    for key, value in fields.items():
        if key == "outcome":
            continue
        shown = value if isinstance(value, str) else json.dumps(value, separators=(", ", ": "))
        rows.append(f"| {markup.text(key)} | {markup.text(shown)} |")  # text() escapes any "|"
    return "\n".join(rows) if len(rows) > 2 else f"*log line {line}: no other fields*"


class PicksView:
    """The Picks tab's controls and the attempt open in this client."""

    def __init__(self, view: LabellingView, gui: viser.GuiApi) -> None:
        self.view = view
        self.gui = gui
        #: outcome, cause, model version, scene id filters (``any``: no filter)
        self.filters = {"outcome": ANY, "cause": ANY, "model": ANY, "scene": ANY}
        self.open: PickAttempt | None = None
        self.show_alternatives = False
        self.show_swept = True
        self.summary = gui.add_markdown("")
        self.outcome = gui.add_dropdown("Outcome", (ANY, "success", "failure"), initial_value=ANY)
        self.outcome.on_update(lambda e: self.set_filter(outcome=e.target.value))
        self.cause_filter = gui.add_dropdown("Cause", (ANY,), initial_value=ANY)
        self.cause_filter.on_update(lambda e: self.set_filter(cause=e.target.value))
        self.model = gui.add_dropdown("Model version", (ANY,), initial_value=ANY)
        self.model.on_update(lambda e: self.set_filter(model=e.target.value))
        self.scene = gui.add_dropdown("Scene", (ANY,), initial_value=ANY)
        self.scene.on_update(lambda e: self.set_filter(scene=e.target.value))
        self.attempts = gui.add_dropdown("Attempt", (NO_ATTEMPT,), initial_value=NO_ATTEMPT)
        self.attempts.on_update(lambda e: self.choose(e.target.value))
        self.detail = gui.add_markdown("*no attempt open*")
        self.alternatives = gui.add_checkbox(f"CNN's top {ALTERNATIVES} alternatives", initial_value=False)
        self.alternatives.on_update(lambda e: self.set_show_alternatives(e.target.value))
        self.swept = gui.add_checkbox("Swept points (red)", initial_value=True)
        self.swept.on_update(lambda e: self.set_show_swept(e.target.value))
        self.cause = gui.add_dropdown("Set cause", (NO_CAUSE, *CAUSES), initial_value=NO_CAUSE, disabled=True)
        self.cause.on_update(lambda e: self.set_cause(e.target.value))
        self.note = gui.add_text("Pick note", initial_value="", hint="kept with the attempt")
        gui.add_button("Save note").on_click(lambda _e: self.save_note(self.note.value))
        self.crop = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="CNN crop (red dot: predicted approach)")
        self._scene_names: dict[str, str] = {}
        self.refresh_list()

    # the list ------------------------------------------------------------------------------------

    @property
    def store(self):
        """The database, for reads; edits go through the app's :class:`annotator.labels.LabelBook`."""
        return self.view.app.book.store

    def scene_name(self, scene_id: str) -> str:
        """The catalog's name of a scene (its file name when the app does not serve it)."""
        if scene_id not in self._scene_names:
            index = self.view.scene_index_of_scene(scene_id)
            if index is not None:
                name = self.view.app.catalog.entries[index].name
            else:
                try:
                    name = self.store.scene(scene_id).path.name
                except BinpickError:
                    name = scene_id
            self._scene_names[scene_id] = f"{name} ({scene_id[:8]})"
        return self._scene_names[scene_id]

    def listed(self) -> list[PickAttempt]:
        """The attempts passing the filters, oldest first."""
        f = self.filters
        scene = None if f["scene"] == ANY else next((s for s, n in self._scene_names.items() if n == f["scene"]), None)
        return self.store.pick_attempts(
            outcome=None if f["outcome"] == ANY else f["outcome"],
            cause=None if f["cause"] == ANY else f["cause"],
            model_version=None if f["model"] == ANY else f["model"],
            scene_id=scene,
        )

    def refresh_list(self) -> None:
        """Filter options from every attempt, the list of those passing, the summary."""
        every = self.store.pick_attempts()
        causes = sorted({a.failure_cause for a in every if a.failure_cause})
        if any(not a.success and not a.failure_cause for a in every):
            causes.append(NO_CAUSE)
        self._set_options(self.cause_filter, (ANY, *causes))
        self._set_options(self.model, (ANY, *sorted({a.model_version for a in every if a.model_version})))
        self._set_options(self.scene, (ANY, *sorted({self.scene_name(a.scene_id) for a in every if a.scene_id})))
        listed = self.listed()
        options = (NO_ATTEMPT, *[attempt_option(a) for a in listed[-LIST_MAX:]])
        self._set_options(self.attempts, options)
        if self.open is not None and attempt_option(self.open) in options:
            self.attempts.value = attempt_option(self.open)
        n, ok = len(every), sum(a.success for a in every)
        agreement = self.store.robot_agreement()
        agree = (
            f"{agreement['agreeing']} of {agreement['candidates']} candidates ({100 * agreement['fraction']:.0f} %)"
            if agreement["candidates"]
            else "no candidate labelled by both yet"
        )
        if not n:
            self.summary.content = (
                "*no robot attempts in this database: `binpick picks import --db DB LOG.jsonl`"
                " or `binpick serve --picks LOG.jsonl`*"
            )
            return
        shown = f" (the newest {LIST_MAX} listed)" if len(listed) > LIST_MAX else ""
        self.summary.content = (
            f"**{n} attempts**, {ok} succeeded ({100 * ok / n:.0f} %) · {len(listed)} pass the filters{shown}  \n"
            f"operators agree with the robot on {agree}"
        )

    @staticmethod
    def _set_options(dropdown, options: tuple[str, ...]) -> None:
        if tuple(dropdown.options) != options:
            value = dropdown.value
            dropdown.options = options
            dropdown.value = value if value in options else options[0]

    def set_filter(self, **changes: str) -> None:
        """Change filters (``outcome``, ``cause``, ``model``, ``scene``); the list follows."""
        if all(self.filters[k] == v for k, v in changes.items()):
            return
        self.filters.update(changes)
        self.refresh_list()

    def choose(self, option: str) -> None:
        """An attempt picked in the list."""
        if option == NO_ATTEMPT or (self.open is not None and option == attempt_option(self.open)):
            return
        self.open_pick(int(option.split()[0][1:]))

    # the open attempt ----------------------------------------------------------------------------

    def open_pick(self, pick_id: int) -> bool:
        """Open attempt ``pick_id``: its scene, its candidate selected, drawn as executed."""
        view = self.view
        try:
            attempt = self.store.pick_attempt(pick_id)
        except BinpickError as error:
            view.notify("Pick", str(error), error=True)
            return False
        index = view.scene_index_of_scene(attempt.scene_id) if attempt.scene_id else None
        if index is None:
            index = view.scene_index_of_candidate(attempt.candidate_id)
        if index is None:
            view.notify("Pick", f"pick {pick_id}: its scene is none of the served scenes", error=True)
            return False
        with view.lock:
            self.open = attempt
            if index != view.state.scene_index and not view.open_scene(index):
                self.open = None
                return False
            assert view.grasps is not None
            found = view.grasps.index_of(attempt.candidate_id)
            if found is None:
                view.notify("Pick", f"pick {pick_id}: its candidate is not shown in that scene", error=True)
                self.open = None
                return False
            if view.scene_view.sample is not None and view.grasps.scene.intensity is not None:
                view.set_cloud_color("intensity")  # a grey cloud: the red points stand out
            view.select(found, centre=True)
        self.cause.disabled = attempt.success
        self.cause.options = self._cause_options(attempt)
        self.cause.value = attempt.failure_cause or NO_CAUSE
        self.note.value = attempt.notes or ""
        self.refresh_list()
        return True

    @staticmethod
    def _cause_options(attempt: PickAttempt) -> tuple[str, ...]:
        extra = () if attempt.failure_cause in (None, *CAUSES) else (attempt.failure_cause,)
        return (NO_CAUSE, *CAUSES, *extra)

    def _is_open(self, index: int) -> bool:
        g = self.view.grasps
        return (
            self.open is not None
            and g is not None
            and g.scene_id == self.open.scene_id
            and int(g.candidates.ids[index]) == self.open.candidate_id
        )

    def pose(self, index: int) -> tuple[np.ndarray, float] | None:
        """The executed pose (4, 4) and opening (metres) when candidate ``index`` is the open
        attempt's; None otherwise (the candidate's own pose is drawn)."""
        if not self._is_open(index):
            return None
        a, g = self.open, self.view.grasps
        assert a is not None and g is not None
        width = float(a.width_m) if a.width_m is not None else float(g.candidates.width_m[index])
        if a.T_camera_gripper is not None:
            return np.asarray(a.T_camera_gripper), width
        return g.pose(index, self.view.app.scorer, a.approach == "6dof"), width

    def draw(self, index: int | None) -> None:
        """Draw the open attempt when candidate ``index`` is its candidate, else nothing of it."""
        view, overlay = self.view, self.view.pick_overlay
        executed = None if index is None else self.pose(index)
        if index is None or executed is None:
            overlay.hide()
            self.detail.content = "*no attempt open*" if self.open is None else self.detail.content
            return
        g = view.grasps
        assert g is not None and self.open is not None
        T, width = executed
        swept = g.swept_points(T, width)
        overlay.show(T, width, g.gripper, swept if self.show_swept else swept[:0])
        overlay.show_alternatives(self._alternative_jaws(index) if self.show_alternatives else None)
        self.detail.content = self._detail_markdown(index, len(swept))
        self.crop.image = view.crop_image(index)

    def _alternative_jaws(self, index: int) -> np.ndarray:
        """(K, 4, 2, 3) rectangles (two jaws, two sides; camera frame, metres) of the CNN's
        best-scored candidates other than ``index``."""
        g = self.view.grasps
        assert g is not None
        order = np.argsort(-g.scores, kind="stable")
        best = order[order != index][:ALTERNATIVES]
        jaws, sides = rectangle_segments(g.candidates.subset(best), g.gripper.finger_width_m)
        return np.concatenate([jaws, sides], axis=1)

    def _detail_markdown(self, index: int, swept: int) -> str:
        a, g = self.open, self.view.grasps
        assert a is not None and g is not None
        kind = "CNN score" if g.score_kind == "cnn" else "sampler quality"
        rank = int((g.scores > g.scores[index]).sum()) + 1
        how = "named in the log" if a.T_camera_gripper is None else ("matched" if a.matched else "made from the pose")
        cause = "" if a.success else f" · cause **{markup.text(a.failure_cause or 'none')}**"
        if a.cause_set_by:
            cause += f" (set by {markup.text(a.cause_set_by)})"
        extra = {k: v for k, v in a.record.items() if k not in ("scene", "T_camera_gripper", "T_world_gripper")}
        lines = [
            f"**pick #{a.id}** {'✓ success' if a.success else '✗ failure'}{cause} · {a.approach} · "
            f"model {markup.text(a.model_version or '-')} · {a.created_at}",
            f"candidate `{int(g.candidates.ids[index]) & 0xFFFFFFFFFFFFFFFF:016x}` ({how}) · {kind} "
            f"**{g.scores[index]:.2f}** (rank {rank} of {len(g)})",
            f"{'⚠' if swept else '·'} **{swept}** cloud points in the gripper's swept volume (red)",
        ]
        if a.notes:
            lines.append(f"note: {markup.text(a.notes)}")
        return "  \n".join(lines) + "\n\n" + log_line_table(a.log_line, extra)

    # edits ---------------------------------------------------------------------------------------

    def set_show_alternatives(self, show: bool) -> None:
        self.show_alternatives = bool(show)
        self.alternatives.value = self.show_alternatives
        if self.view.state.selected is not None:
            self.draw(self.view.state.selected)

    def set_show_swept(self, show: bool) -> None:
        """Show or hide the red points inside the gripper's swept volume."""
        self.show_swept = bool(show)
        self.swept.value = self.show_swept
        if self.view.state.selected is not None:
            self.draw(self.view.state.selected)

    def set_cause(self, cause: str) -> None:
        """Set or correct the open failed attempt's cause; the robot's label follows."""
        a, view = self.open, self.view
        if a is None or a.success or cause == (a.failure_cause or NO_CAUSE):
            return
        try:
            self.open = view.app.book.set_pick_cause(a.id, None if cause == NO_CAUSE else cause, view.who())
        except BinpickError as error:
            self.cause.value = a.failure_cause or NO_CAUSE
            view.write_failed("Cause not saved", error)
            return
        view.labels_written(self.open.scene_id)
        self.refresh_list()
        if view.state.selected is not None:
            self.draw(view.state.selected)

    def save_note(self, text: str) -> None:
        """Replace the open attempt's note."""
        if self.open is None:
            self.view.notify("Pick note", "open an attempt first", error=True)
            return
        try:
            self.open = self.view.app.book.set_pick_note(self.open.id, text)
        except BinpickError as error:
            self.view.write_failed("Note not saved", error)
            return
        if self.view.state.selected is not None:
            self.draw(self.view.state.selected)
