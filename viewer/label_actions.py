"""The labelling and navigation actions of one client's view (:class:`LabelActions`).

Each is what a key, a button or a field of the panel asks for: label, undo, relabel, move through
the queue, go to a candidate or an attempt, change the operator, the order or the filters. They
change the session and then show the selection (:class:`viewer.client_view.ClientView`, which
mixes them in, draws).
"""

from __future__ import annotations

import threading
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from annotator.queue import CandidateFilter
from annotator.session import LabellingSession, NothingToUndo
from store.errors import BinpickError
from viewer import navigation
from viewer.frames import transform

if TYPE_CHECKING:
    import viser

    from annotator.grasps import SceneGrasps
    from viewer.candidate_overlay import CandidateOverlay
    from viewer.panel import Panel
    from viewer.protocols import ServedApp
    from viewer.scene_view import SceneView
    from viewer.state import GuiState

#: how far (metres) from a click's ray a candidate's centre may lie to be picked
CLICK_RADIUS_M = 0.02
#: where a browser keeps its operator name between visits
OPERATOR_KEY = "binpick.operator"


class LabelActions:
    """The actions of one client's panel and keys; mixed into :class:`viewer.client_view.ClientView`."""

    if TYPE_CHECKING:  # what ClientView provides
        app: ServedApp
        client: viser.ClientHandle
        state: GuiState
        session: LabellingSession
        grasps: SceneGrasps | None
        gui: Panel
        candidates: CandidateOverlay
        scene_view: SceneView
        _lock: threading.RLock
        _centre_next: bool

        @property
        def scene_id(self) -> str | None: ...
        def open_scene(self, index: int) -> bool: ...
        def open_next_scene(self) -> None: ...
        def next_scene_with_work(self) -> int | None: ...
        def show_selection(self, recolour: bool = False, move_view: bool = True) -> None: ...
        def redraw_candidates(self) -> None: ...
        def notify(self, title: str, body: str, error: bool = False) -> None: ...
        def write_failed(self, title: str, error: BinpickError) -> None: ...

    # labels -------------------------------------------------------------------------------------

    def label(self, label: str) -> None:
        """Label the selected candidate (F / X / S) and move on to the next one."""
        with self._lock:
            if self.grasps is None or self.session.selected is None:
                if self.grasps is not None and self.session.scene_finished:
                    self.notify("Scene finished", self.finished_hint())
                return
            try:
                decision = self.session.label(label, note=self.gui.note.value.strip() or None)
            except BinpickError as error:
                self.write_failed("Label not saved", error)
                return
            self.state.operator = self.session.operator
            self.gui.note.value = ""
            if decision.flag:
                self.notify("Label contradicts physics", decision.flag, error=True)
            self.show_selection(recolour=True)  # the recolouring is cheap: colours of line segments
            if self.session.scene_finished:
                self.notify("Scene finished", self.finished_hint())
        self.app.labels_changed(decision.scene_id, self)

    def finished_hint(self) -> str:
        """What to do on a finished scene: N and the scene it opens, or that every scene is done."""
        index = self.next_scene_with_work()
        if index is None:
            return "every scene's candidates are labelled"
        name = self.app.catalog.entries[index].name
        return f"{self.app.config.hotkeys.next} for the next scene with work ({index + 1}. {name})"

    def undo(self) -> None:
        """Undo this tab's last label still in effect and go back to its candidate."""
        with self._lock:
            try:
                written = self.session.undo()
            except NothingToUndo as error:
                self.notify("Nothing to undo", str(error))
                return
            except BinpickError as error:
                self.write_failed("Cannot undo", error)
                return
            if self.grasps is not None and self.app.book.scene_of(written.candidate_id) == self.grasps.scene_id:
                self.show_selection(recolour=True)
        scene_id = self.app.book.scene_of(written.candidate_id)
        if scene_id is not None:
            self.app.labels_changed(scene_id, self)

    def relabel(self, row: int, label: str) -> None:
        """Change the label of recent decision ``row`` (0 = newest)."""
        with self._lock:
            recent = list(self.session.recent)
            if not 0 <= row < len(recent):
                return
            if recent[row].scene_id != self.scene_id:
                self.go_to_recent(row)  # a decision from an earlier scene: open it first
            try:
                self.session.relabel(recent[row].event_id, label)
            except BinpickError as error:
                self.write_failed("Cannot change that label", error)
                return
            self.redraw_candidates()
            self.show_selection()
        self.app.labels_changed(recent[row].scene_id, self)

    def go_to_recent(self, row: int) -> None:
        """Select the candidate of recent decision ``row`` (opening its scene when needed)."""
        recent = list(self.session.recent)
        if not 0 <= row < len(recent):
            return
        d = recent[row]
        if d.scene_id != self.scene_id:
            index = next((i for i, sid in self.app.catalog.scene_ids.items() if sid == d.scene_id), None)
            if index is None:
                return
            self.open_scene(index)
        self.select(d.index)

    def go_to(self, text: str) -> int | None:
        """Select a candidate by its id (16 hex digits, as the panel and ``binpick report`` show it),
        opening its scene first when it is another one; returns its index, None when not found."""
        target = navigation.parse_go_to(text)
        if target.pick_id is not None:  # a robot attempt by its id (as the Picks tab lists it: #12)
            opened = self.gui.picks.open_pick(target.pick_id)
            if opened:
                self.gui.go_to.value = ""
            return self.state.selected if opened else None
        if target.error is not None:
            self.notify("Go to", target.error, error=True)
            return None
        if target.candidate_id is None:
            return None
        candidate_id = target.candidate_id
        text = text.strip().lower()
        index = self.grasps.index_of(candidate_id) if self.grasps is not None else None
        if index is None:
            scene = self.scene_index_of_candidate(candidate_id)
            if scene is None:
                self.notify("Go to", f"candidate {text} is in none of the served scenes", error=True)
                return None
            self.open_scene(scene)
            index = self.grasps.index_of(candidate_id) if self.grasps is not None else None
            if index is None:
                self.notify("Go to", f"candidate {text} is not sampled in that scene any more", error=True)
                return None
        self.select(index)
        self.gui.go_to.value = ""
        return index

    def scene_index_of_candidate(self, candidate_id: int) -> int | None:
        """The catalog index of the scene holding ``candidate_id`` (from the database)."""
        return navigation.scene_index_of_candidate(self.app.catalog, self.app.book.store, candidate_id)

    def scene_index_of_scene(self, scene_id: str) -> int | None:
        """The catalog index of scene ``scene_id`` (loaded, or found by its recorded path)."""
        return navigation.scene_index_of_scene(self.app.catalog, self.app.book.store, scene_id)

    def who(self) -> str:
        """The operator name edits are recorded under (empty: none entered yet)."""
        return self.session.operator

    def labels_written(self, scene_id: str | None) -> None:
        """Labels of ``scene_id`` were written outside the session (a pick's cause changed the
        robot's label): re-read them, recolour here and in every other client showing the scene."""
        if scene_id is None:
            return
        try:
            self.app.book.refresh(scene_id)
        except KeyError:  # the scene is not registered in this app: nothing shown to recolour
            return
        with self._lock:
            self.redraw_candidates()
            self.gui.update_panel()
        self.app.labels_changed(scene_id, self)

    def next(self) -> None:
        """The next candidate of the queue; on a finished scene, the next scene with work (key N)."""
        with self._lock:
            if self.grasps is not None and self.session.scene_finished:
                self.open_next_scene()
                return
            if self.session.next() is None and self.session.finished:
                self.notify("Queue done", "nothing left to label in this scene with these filters")
            self.show_selection()

    def previous(self) -> None:
        with self._lock:
            self.session.previous()
            self.show_selection()

    def select(self, index: int, centre: bool = False) -> None:
        """Select candidate ``index`` of the open scene (a click in 3D, a go-to); ``centre``: turn
        the view to it and pull in, as key C does (a robot attempt opened)."""
        with self._lock:
            self.session.select(index)
            self._centre_next = self._centre_next or centre
            self.show_selection()

    def select_by_ray(self, origin_world: np.ndarray, direction_world: np.ndarray) -> int | None:
        """Select the shown candidate whose centre lies nearest a click's ray; None if none is near."""
        if self.grasps is None or not len(self.candidates.shown):
            return None
        T = self.scene_view.T_world_camera
        centres = transform(T, self.grasps.candidates.center_m[self.candidates.shown])
        d = np.asarray(direction_world, dtype=np.float64)
        d = d / max(float(np.linalg.norm(d)), 1e-12)
        rel = centres - np.asarray(origin_world, dtype=np.float64)
        along = rel @ d
        dist = np.linalg.norm(rel - along[:, None] * d, axis=1)
        dist[along <= 0] = np.inf
        best = int(np.argmin(dist))
        if not np.isfinite(dist[best]) or dist[best] > CLICK_RADIUS_M:
            return None
        index = int(self.candidates.shown[best])
        self.select(index)
        return index

    # operator, queue order and filters ---------------------------------------------------------

    def set_operator(self, name: str) -> None:
        """Label as ``name`` from now on (the text field); an empty field blocks labelling."""
        if name.strip() == self.session.operator:
            return
        try:
            self.session.set_operator(name)
        except BinpickError as error:
            still = (
                f"still labelling as {self.session.operator!r}" if self.session.operator else "enter a name to label"
            )
            self.notify("Operator name", f"{error}; {still}", error=True)
            return
        self.state.operator = self.session.operator
        self.gui.operator.value = self.session.operator
        self.client.local_storage.set_item(OPERATOR_KEY, self.session.operator)
        self.gui.update_panel()

    def set_order(self, order: str) -> None:
        if order == self.state.order:
            return
        with self._lock:
            self.state.order = order
            self.session.set_order(order)
            self.gui.order.value = order
            self.show_selection()

    def set_skip_labelled_by(self, who: str) -> None:
        """Whose labels the queue moves past: "anyone" (split the work) or "me" (agreement)."""
        if who == self.state.skip_labelled_by:
            return
        with self._lock:
            try:
                self.session.set_skip_labelled_by(who)
            except BinpickError as error:
                self.notify("Queue", str(error), error=True)
                return
            self.state.skip_labelled_by = who
            self.gui.skip_labelled_by.value = who
            self.show_selection()

    def set_filter(
        self,
        label: str | None = None,
        score_range: tuple[float, float] | None = None,
        source: str | None = None,
        operator: str | None = None,
    ) -> None:
        """Change any of the filters (None keeps one); the overlay and the queue follow."""
        s = self.state
        new = (
            label or s.label_filter,
            tuple(score_range) if score_range is not None else s.score_range,
            source or s.source_filter,
            operator or s.operator_filter,
        )
        if new == (s.label_filter, s.score_range, s.source_filter, s.operator_filter):
            return
        try:
            f = CandidateFilter(
                new[0], (float(new[1][0]), float(new[1][1])), new[2], new[3], self.session.filter.candidates
            )
        except BinpickError as error:
            self.notify("Filter", str(error), error=True)
            return
        with self._lock:
            s.label_filter, s.score_range, s.source_filter, s.operator_filter = (
                f.label,
                f.score_range,
                f.source,
                f.operator,
            )
            self.gui.sync_filters()
            self.session.set_filter(f)
            self.redraw_candidates()
            self.show_selection()

    def review(self, candidate_ids: frozenset[int] | None) -> None:
        """Queue only ``candidate_ids`` (a report's likely label errors: labelled, so the label filter
        becomes "labelled"), or every candidate again (None); N / P and the label keys as usual."""
        f = replace(self.session.filter, candidates=candidate_ids, label="all" if candidate_ids is None else "labelled")
        with self._lock:
            self.state.label_filter = f.label
            self.gui.sync_filters()
            self.session.set_filter(f)
            self.redraw_candidates()
            self.show_selection()
