"""One browser client's view (:class:`ClientView`): its GUI, its scene subtree and its labelling session.

Thin by design: the view owns a :class:`LabellingSession` (the workflow) and the helpers that draw
(scene view, candidate overlay, prediction overlay, gripper preview); GUI callbacks are one line
calling the plain methods here and in :class:`viewer.label_actions.LabelActions`, which tests call
without a browser. The server-wide app is seen through :class:`viewer.protocols.ServedApp`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np
import viser

from annotator.grasps import SceneGrasps, Scorer
from annotator.session import LabellingSession, NoOperatorError
from model.approach import VIEW_AXIS
from store.errors import BinpickError
from viewer import camera, navigation
from viewer.camera import CAMERA_SETTLE_S, IN_VIEW_MARGIN
from viewer.candidate_overlay import CandidateOverlay, legend_markdown
from viewer.crop_view import candidate_crop
from viewer.frames import transform
from viewer.gripper_preview import GripperPreview
from viewer.label_actions import OPERATOR_KEY, LabelActions
from viewer.panel import Panel
from viewer.panel_first import send_separately
from viewer.pick_overlay import PickOverlay
from viewer.prediction_overlay import PredictionOverlay
from viewer.protocols import ServedApp
from viewer.scene_view import SceneView
from viewer.state import GuiState

log = logging.getLogger("binpick.app")

#: candidates after the selected one whose details and hints are computed ahead (annotator.prefetch)
PREFETCH = 3
#: labels written elsewhere recolour a tab with its own next 3D update, or after this long without
#: one, seconds (a scene message in between would hold the tab's next panel until the page renders)
RECOLOUR_QUIET_S = 1.0


class ClientView(LabelActions):
    """One browser client: its GUI, its scene subtree and its labelling session."""

    def __init__(self, app: ServedApp, client: viser.ClientHandle) -> None:
        self.app = app
        self.client = client
        cfg = app.config
        self.state = GuiState(operator=cfg.operator, order=cfg.order)
        self.holder = f"{app.instance}:{client.client_id}"
        self.session = LabellingSession(
            app.book, app.scorer, cfg.operator, order=cfg.order, seed=client.client_id, lease_holder=self.holder
        )
        self.grasps: SceneGrasps | None = None
        self.scene_view = SceneView(client)
        self.candidates = CandidateOverlay(client)
        self.prediction = PredictionOverlay(client)
        self.gripper = GripperPreview(client, app.catalog.gripper)
        self.pick_overlay = PickOverlay(client)
        self.ready = False
        self._lock = threading.RLock()
        self.gui = Panel(self)
        self._settle_until = 0.0
        #: the next show_selection turns the view even if the selection is in view (a new scene, key C)
        self._centre_next = True
        #: labels changed elsewhere and the candidates' colours do not show it yet (see refresh_labels)
        self._recolour_due = False
        self._last_shown = 0.0
        self._recolour_timer: threading.Timer | None = None
        self._timer_lock = threading.Lock()
        client.camera.on_update(lambda _camera: self.on_camera_update())

    @property
    def scene_id(self) -> str | None:
        return None if self.grasps is None else self.grasps.scene_id

    @property
    def lock(self) -> threading.RLock:
        """This client's lock (the Picks tab takes it around opening an attempt)."""
        return self._lock

    def start(self) -> None:
        self.open_scene(self.state.scene_index)
        if self.app.config.picks_first:
            failed = self.app.book.store.pick_attempts(outcome="failure")
            if failed:
                self.gui.picks.open_pick(failed[0].id)
        self._settle_until = time.monotonic() + CAMERA_SETTLE_S
        self.ready = True
        threading.Thread(target=self.restore_operator, name="operator-name", daemon=True).start()

    def restore_operator(self, timeout_s: float = 5.0) -> None:
        """Take the operator name this browser used last time (kept in its localStorage)."""
        try:
            name = self.client.local_storage.get_item(OPERATOR_KEY, timeout=timeout_s)
        except Exception:  # no answer, a closed tab or a stopped server: keep the default name
            return
        if name:
            self.set_operator(name)

    # scenes -------------------------------------------------------------------------------------

    def open_scene(self, index: int) -> bool:
        """Show scene ``index`` with its candidates; select the first of this client's queue.
        False (and a notification) when the scene cannot be loaded."""
        with self._lock:
            try:
                grasps = self.app.catalog.get(index)
            except BinpickError as error:
                self.notify("Cannot open scene", str(error), error=True)
                self.gui.update_panel()
                return False
            self.state.scene_index = index
            self.grasps = grasps
            self.gui.scene.value = self.gui.scene_options()[index]
            self.draw_cloud()
            self.look_at_scene()
            self._centre_next = True
            self.candidates.set_candidates(grasps.candidates, self.app.catalog.gripper.finger_width_m)
            self.session.open_scene(grasps)
            self.redraw_candidates()
            self.show_selection()
            self.app.catalog.prefetch(index + 1)
            return True

    def draw_cloud(self) -> None:
        """The open scene's cloud, without stray depth unless the View tab asks for it."""
        assert self.grasps is not None
        max_points = None if self.state.full_resolution else self.app.config.max_points
        hide = None if self.state.show_stray else self.grasps.stray_depth()
        sample = self.scene_view.show(
            self.grasps.scene, self.grasps.point_map, self.state.cloud_color, max_points, hide
        )
        self.gui.show_stray_count(sample.hidden, int(np.count_nonzero(self.grasps.stray_depth())))

    def look_at_scene(self) -> None:
        """Put this client's view where the sensor was, looking at the middle of the scene."""
        position, look_at = self.scene_view.viewpoint()
        camera.look_from(self.client.camera, position, look_at)

    def next_scene_with_work(self) -> int | None:
        """The next scene in the list (after this one) that still has unlabelled candidates and
        did not fail to load."""
        return navigation.next_scene_with_work(self.app.catalog, self.app.progress(), self.state.scene_index)

    def open_next_scene(self) -> None:
        """Open the next scene with work left (the "Next scene" button)."""
        while (index := self.next_scene_with_work()) is not None:
            if self.open_scene(index):
                return
        broken = [self.app.catalog.entries[i].name for i in sorted(self.app.catalog.errors)]
        skipped = f"; {len(broken)} scene(s) could not be loaded: {', '.join(broken)}" if broken else ""
        self.notify("All done", f"every scene's candidates are labelled{skipped}", error=bool(broken))

    def use_scorer(self, scorer: Scorer) -> None:
        """Another model's scores for the open scene (the catalog re-scores its candidates): the queue
        follows them, and only what the model decides is drawn again (rectangle colours, scores, the
        approach arrow, the gripper, the crop). The cloud, the camera and the selected candidate stay.
        A scene whose candidates changed meanwhile (or none open) is opened again instead."""
        with self._lock:
            self.session.scorer = scorer
            old = self.grasps
            try:
                grasps = self.app.catalog.get(self.state.scene_index)
            except BinpickError as error:
                self.notify("Cannot re-score scene", str(error), error=True)
                self.gui.update_panel()
                return
            if old is None or not np.array_equal(old.candidates.ids, grasps.candidates.ids):
                self.open_scene(self.state.scene_index)
                return
            self.grasps = grasps
            self.session.rescore(grasps)
            self.redraw_candidates()
            self.show_selection(move_view=False)

    def show_help(self) -> None:
        """The hotkeys in an overlay (key H, or the Keys button)."""
        with self.client.gui.add_modal("Keys") as modal:
            self.client.gui.add_markdown(self.gui.help_markdown())
            self.client.gui.add_button("Close").on_click(lambda _e: modal.close())
        self.help_modal = modal

    # view options -------------------------------------------------------------------------------

    def set_color_by(self, color_by: str) -> None:
        self._set_view_option("color_by", color_by, self.redraw_candidates)

    def set_cloud_color(self, cloud_color: str) -> None:
        self._set_view_option("cloud_color", cloud_color, self._redraw_all)

    def _redraw_all(self) -> None:
        self.draw_cloud()
        self.redraw_candidates()  # the candidates' colours follow the cloud's

    def set_full_resolution(self, full: bool) -> None:
        self._set_view_option("full_resolution", full, self.draw_cloud)

    def set_show_stray(self, show: bool) -> None:
        """Draw (or hide) depth far outside the guards' working volume."""
        self._set_view_option("show_stray", show, self.draw_cloud)

    def set_six_dof(self, six_dof: bool) -> None:
        self._set_view_option("six_dof", six_dof, self.show_selection)

    def set_show_gripper(self, show: bool) -> None:
        """Show or hide the gripper at the selected pose (the approach arrow stays)."""
        self._set_view_option("show_gripper", show, self.show_selection)

    def _set_view_option(self, name: str, value: str | bool, redraw: Callable[[], None]) -> None:
        """Set ``GuiState.<name>`` and its panel control of the same name; redraw what it changes."""
        if value == getattr(self.state, name):
            return
        setattr(self.state, name, value)
        getattr(self.gui, name).value = value
        redraw()

    # drawing ------------------------------------------------------------------------------------

    def redraw_candidates(self) -> None:
        """Draw every candidate passing the filters, coloured by label or score."""
        if self.grasps is None:
            return
        self._recolour_due = False
        shown = np.flatnonzero(self.session.visible_mask())
        labels = self.session.labels
        colors = self.candidates.colors(labels.codes, self.grasps.scores, self.state.color_by, self.state.cloud_color)
        self.candidates.draw(shown, colors)
        self.state.shown = len(shown)
        self.gui.legend.content = legend_markdown(self.state.color_by, labels.counts(), self.state.cloud_color)

    def refresh_labels(self) -> None:
        """Labels changed elsewhere (another tab, another process): the panel at once (a GUI-only
        frame, applied by the page on arrival); the candidates' colours with this tab's own next 3D
        update, or after RECOLOUR_QUIET_S without one. A scene message sent between this tab's key
        presses would hold its next panel until the page renders (:mod:`viewer.panel_first`)."""
        with self._lock:
            self.gui.update_panel()
            self._recolour_due = True
        self._schedule_recolour(RECOLOUR_QUIET_S)

    def _schedule_recolour(self, delay_s: float) -> None:
        with self._timer_lock:
            if self._recolour_timer is None:
                self._recolour_timer = threading.Timer(delay_s, self._recolour_when_quiet)
                self._recolour_timer.daemon = True
                self._recolour_timer.start()

    def _recolour_when_quiet(self) -> None:
        """The timer of refresh_labels: recolour once this tab has shown nothing for RECOLOUR_QUIET_S."""
        with self._timer_lock:
            self._recolour_timer = None
        if not self._recolour_due or self.client.client_id not in self.app.clients:
            return
        wait = self._last_shown + RECOLOUR_QUIET_S - time.monotonic()
        if wait > 0:
            self._schedule_recolour(wait)
            return
        try:
            with self._lock, self.client.atomic():
                if self._recolour_due:
                    self.redraw_candidates()
        except Exception:  # a tab closing meanwhile
            log.exception("recolouring client %s", self.client.client_id)

    def show_selection(self, recolour: bool = False, move_view: bool = True) -> None:
        """Show the selected candidate: the panel first (its id, score, hints and crop, in a
        websocket frame of its own, which the page applies on arrival: :mod:`viewer.panel_first`),
        then in 3D (highlight, gripper, approach; the view turned to it), again in a frame of its
        own. ``recolour``: redraw the candidates' colours too (a label changed), after the 3D part
        in a later frame, with labels written elsewhere meanwhile: the page's frame that applies a
        recolouring rebuilds every shown rectangle's lines, and the highlight does not wait for it.
        ``move_view``: turn the view to it as a new scene, key C or leaving the view ask; False:
        the camera stays."""
        self.state.selected = self.session.selected
        with self.client.atomic():
            self._show_selection_panel()
        send_separately(self.client)
        with self.client.atomic():
            self._show_selection_in_scene(move_view)
        if recolour or self._recolour_due:
            send_separately(self.client)
            with self.client.atomic():
                self.redraw_candidates()
        self._last_shown = time.monotonic()
        if self.grasps is not None:  # what the next key presses will show, computed meanwhile
            upcoming = self.session.upcoming(PREFETCH)
            self.app.prefetcher.request(self.grasps, upcoming, self.app.scorer, self.state.six_dof)

    def _show_selection_panel(self) -> None:
        """The selected candidate in the panel (GUI messages only)."""
        self.gui.update_panel()  # what the operator reads next
        index = self.state.selected
        if self.grasps is not None and index is not None:
            self.gui.show_crop(self._crop_image(index))

    def _show_selection_in_scene(self, move_view: bool = True) -> None:
        """The selected candidate in 3D: its highlight, gripper and approach; the view turned to it
        unless ``move_view`` is False."""
        g = self.grasps
        index = self.state.selected
        if g is None or index is None:
            self.candidates.select(None)
            self.gripper.hide()
            self.prediction.hide()
            self.gui.picks.draw(None)
            return
        c = g.candidates
        scorer = self.app.scorer
        detail = g.detail(index, scorer)
        executed = self.gui.picks.pose(index)  # the open robot attempt's pose, when this is its candidate
        T, width = (
            executed if executed is not None else (g.pose(index, scorer, self.state.six_dof), float(c.width_m[index]))
        )
        self.candidates.select(index)
        if self.state.show_gripper:
            self.gripper.show(T, width)
        else:
            self.gripper.hide()
        self.gui.picks.draw(index)
        L = g.gripper.approach_length_m
        v4 = -L * VIEW_AXIS
        v6 = detail.v[0] if np.all(np.isfinite(detail.v[0])) else None
        shown_v = v6 if (self.state.six_dof and v6 is not None) else v4
        self.prediction.show_approach(c.center_m[index], shown_v, v4 if self.state.six_dof else v6)
        if not move_view:
            return
        point = transform(self.scene_view.T_world_camera, c.center_m[index].astype(np.float64))
        if self._centre_next:  # a new scene, key C: turn to it and pull in
            self._centre_next = False
            self.turn_view_to(point)
        elif not self.in_view(point):  # a calm view: it moves only when the selection leaves it
            self.pan_view_to(point)

    def crop_image(self, index: int) -> np.ndarray:
        """The crop the CNN sees for candidate ``index`` (see :meth:`_crop_image`)."""
        return self._crop_image(index)

    def _crop_image(self, index: int) -> np.ndarray:
        """The selected candidate's crop with its jaws and (with a model) the predicted dot."""
        assert self.grasps is not None
        return candidate_crop(self.grasps, index, self.app.scorer)

    # camera -------------------------------------------------------------------------------------

    def in_view(self, point_world: np.ndarray, margin: float = IN_VIEW_MARGIN) -> bool:
        """True when ``point_world`` lies in the inner part of this client's view (``margin``: the
        fraction of the half-width and half-height that counts), in front of the camera."""
        return camera.in_view(self.client.camera, point_world, margin)

    def centre(self) -> None:
        """Key C: turn the view to the selected candidate and pull in to it."""
        with self._lock:
            self._centre_next = True
            self.show_selection()

    def turn_view_to(self, point_world: np.ndarray) -> None:
        """Turn this client's camera to ``point_world`` (pulled in to camera.VIEW_DISTANCE_M at most).

        viser counts a client as connected once it has reported its camera, so the camera of
        every ClientView is known here.
        """
        x, y, z = (float(a) for a in point_world)
        self.state.camera_look_at = (x, y, z)
        camera.turn_to(self.client.camera, point_world, middle_world=self.scene_view.centre_world())

    def pan_view_to(self, point_world: np.ndarray) -> None:
        """Shift this client's camera so it looks at ``point_world`` from the same distance and angle."""
        x, y, z = (float(a) for a in point_world)
        self.state.camera_look_at = (x, y, z)
        camera.pan_to(self.client.camera, point_world)

    def on_camera_update(self) -> None:
        """Just after connecting, the browser may still apply viser's initial camera after ours
        (two message streams): turn the view to the selection again until it sticks."""
        target = self.state.camera_look_at
        if target is None or time.monotonic() > self._settle_until:
            return
        if np.linalg.norm(np.asarray(self.client.camera.look_at) - target) > 1e-3:
            self.turn_view_to(np.asarray(target))

    # telling the operator -----------------------------------------------------------------------

    def write_failed(self, title: str, error: BinpickError) -> None:
        """A label, undo or edit was not written: tell the operator, log it; the selection stays."""
        if not isinstance(error, NoOperatorError):
            log.error(
                "client %s (%s): %s: %s", self.client.client_id, self.session.operator or "no operator", title, error
            )
        self.notify(title, str(error), error=True)
        self.gui.update_panel()

    def notify(self, title: str, body: str, error: bool = False) -> None:
        self.state.status = f"{title}: {body}"
        self.client.add_notification(title, body, auto_close_seconds=6.0, color="red" if error else None)
