"""The binpick app: one :class:`BinpickApp` per server, one :class:`ClientView` per browser client.

Thin by design: each client view owns a :class:`LabellingSession` (the workflow) and the helpers
that draw (scene view, candidate overlay, prediction overlay, gripper preview); GUI callbacks
are one line calling the plain methods below, which tests call without a browser.
"""

from __future__ import annotations

import logging
import re
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import viser

from annotator.catalog import SceneCatalog
from annotator.grasps import SceneGrasps, Scorer
from annotator.hotkeys import Hotkeys
from annotator.labels import LabelBook
from annotator.prefetch import Prefetcher
from annotator.progress import Progress, progress_summary
from annotator.queue import CandidateFilter
from annotator.session import LabellingSession, NoOperatorError, NothingToUndo
from model.approach import VIEW_AXIS
from store.candidates import hex_to_id
from store.db import OPERATOR_PATIENCE, WritePatience
from store.errors import BinpickError, ConfigError
from viewer.candidate_overlay import CandidateOverlay, legend_markdown
from viewer.crop_view import render_crop
from viewer.frames import display_pose, transform
from viewer.gripper_preview import GripperPreview
from viewer.model_control import ModelControl
from viewer.panel import Panel
from viewer.panel_first import send_separately
from viewer.pick_overlay import PickOverlay
from viewer.prediction_overlay import PredictionOverlay
from viewer.scene_view import DEFAULT_MAX_POINTS, SceneView, scene_centre, scene_viewpoint
from viewer.state import GuiState

log = logging.getLogger("binpick.app")

#: how often the database is checked for labels written by other processes, seconds
WATCH_S = 0.25
#: how often the open tabs' leases are renewed, seconds (well inside store.db.store.LEASE_S)
RENEW_S = 10.0
#: how far (metres) from a click's ray a candidate's centre may lie to be picked
CLICK_RADIUS_M = 0.02
#: where a browser keeps its operator name between visits
OPERATOR_KEY = "binpick.operator"
#: for this long after connecting, the view is turned to the selection again if the browser moved it
CAMERA_SETTLE_S = 3.0
#: a selection inside this fraction of the view's half-width and half-height does not move the camera
IN_VIEW_MARGIN = 0.8
#: the view is pulled in to at most this distance from the selected candidate, metres
VIEW_DISTANCE_M = 0.30
#: candidates after the selected one whose details and hints are computed ahead (annotator.prefetch)
PREFETCH = 3
#: labels written elsewhere recolour a tab with its own next 3D update, or after this long without
#: one, seconds (a scene message in between would hold the tab's next panel until the page renders)
RECOLOUR_QUIET_S = 1.0


@dataclass(frozen=True)
class AppConfig:
    """What ``binpick serve`` decides for every client."""

    operator: str = ""
    hotkeys: Hotkeys = field(default_factory=Hotkeys)
    target: int = 24_000
    order: str = "uncertain"
    max_points: int = DEFAULT_MAX_POINTS
    #: the labelling guideline (markdown; raw HTML in it is shown as text), a tab when given
    guide: str | None = None
    #: the Picks tab comes first and each new tab opens the first failed attempt (``serve --picks``)
    picks_first: bool = False
    #: where retrains started in the app write their checkpoints (None: ``models/`` beside the database)
    models_dir: Path | None = None
    #: how long the app's writes (labels, undo, leases, scenes) wait for another process's write
    #: lock before the operator is told (the store the app serves is set to it)
    write_patience: WritePatience = OPERATOR_PATIENCE

    def __post_init__(self) -> None:
        if not isinstance(self.write_patience, WritePatience):
            raise ConfigError(f"write_patience: expected a WritePatience, got {self.write_patience!r}")


class BinpickApp:
    """Serves a scene catalog to every browser client that connects to ``server``."""

    def __init__(self, server: viser.ViserServer, catalog: SceneCatalog, config: AppConfig | None = None) -> None:
        self.server = server
        self.catalog = catalog
        self.book: LabelBook = catalog.book
        self.scorer: Scorer = catalog.scorer
        self.config = config or AppConfig()
        self.book.store.patience = self.config.write_patience  # a person waits on these writes
        self.clients: dict[int, ClientView] = {}
        self._lock = threading.Lock()
        self._refresh_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="refresh")
        #: this server process among others on the same database (lease holders are "instance:client")
        self.instance = uuid.uuid4().hex[:12]
        self._stop = threading.Event()
        self._watcher = threading.Thread(target=self._watch, name="db-watch", daemon=True)
        self.models = ModelControl(self, self.config.models_dir)
        #: computes the next candidates' details and hints before the key press that shows them
        self.prefetcher = Prefetcher()
        server.gui.configure_theme(control_width="large", dark_mode=True, show_share_button=False)
        server.scene.set_up_direction("+z")
        # no shadow maps (each would render the scene again per frame) and no environment map (its
        # prefiltering takes seconds of the first render in a software-rendered browser): the cloud
        # is unlit, the gripper and arrows need only the default lights
        server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        server.scene.configure_environment_map(hdri=None)
        if catalog.is_loaded(0):  # "reset view" and the first view of a new tab: the first scene
            self.set_initial_camera(catalog.get(0))
        server.on_client_connect(self.connect)
        server.on_client_disconnect(lambda client: self.disconnect(client.client_id))
        self._watcher.start()

    def close(self) -> None:
        """Stop watching the database, finish the background recolouring (call before stopping the server)."""
        self._stop.set()
        self.models.close()
        self.prefetcher.close()
        self._watcher.join(timeout=5.0)
        self._refresh_pool.shutdown(wait=True)

    def _watch(self) -> None:
        """Every WATCH_S: labels written by other processes (a second server, an import) are read
        and redrawn; every RENEW_S the open tabs' leases are renewed. Errors are logged, never fatal."""
        last_renew = time.monotonic()
        while not self._stop.wait(WATCH_S):
            if self.book.store.closed:  # the server is shutting down
                return
            try:
                if self.book.changed_elsewhere():
                    self.book.refresh_all()
                    with self._lock:
                        views = list(self.clients.values())
                    for view in views:
                        self._refresh_pool.submit(view.refresh_labels)
                if time.monotonic() - last_renew >= RENEW_S:
                    last_renew = time.monotonic()
                    with self._lock:
                        holders = [v.holder for v in self.clients.values()]
                    self.book.renew(holders)
            except Exception:  # a locked or full database: the next round tries again
                log.exception("watching the database")

    def set_initial_camera(self, grasps: SceneGrasps) -> None:
        """Set viser's initial camera (sent to tabs before anything else) from a scene's viewpoint."""
        T = display_pose(grasps.scene.T_world_camera)
        centre = transform(T, scene_centre(grasps.scene, grasps.point_map))
        position, look_at = scene_viewpoint(T, centre)
        self.server.initial_camera.position = position
        self.server.initial_camera.look_at = look_at

    def connect(self, client: viser.ClientHandle) -> ClientView | None:
        """Build a client's GUI and scene; its first queued candidate is selected at once."""
        try:
            view = ClientView(self, client)
            with self._lock:
                self.clients[client.client_id] = view
            view.start()
        except Exception:  # the server keeps serving the other clients
            traceback.print_exc()
            return None
        return view

    def disconnect(self, client_id: int) -> None:
        with self._lock:
            view = self.clients.pop(client_id, None)
        if view is not None:
            self.models.unsubscribe(view.gui.model_tab.refresh)
            try:
                self.book.release(view.holder)
            except BinpickError as error:  # it expires by itself
                log.warning("releasing the lease of client %s: %s", client_id, error)

    def client(self, client_id: int) -> ClientView:
        return self.clients[client_id]

    def ready_views(self) -> list[ClientView]:
        """The client views whose GUI and scene are built (their first candidate selected)."""
        with self._lock:
            return [v for v in self.clients.values() if v.ready]

    def labels_changed(self, scene_id: str, source: ClientView) -> None:
        """Another client labelled in ``scene_id``: recolour it everywhere else it is open."""
        with self._lock:
            others = [v for v in self.clients.values() if v is not source and v.scene_id == scene_id]
        for view in others:  # off the labelling client's thread: its next candidate comes first
            self._refresh_pool.submit(view.refresh_labels)

    def progress(self, session: LabellingSession | None = None) -> Progress:
        return progress_summary(self.catalog, self.book, self.config.target, session)


class ClientView:
    """One browser client: its GUI, its scene subtree and its labelling session."""

    def __init__(self, app: BinpickApp, client: viser.ClientHandle) -> None:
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
        cam = self.client.camera
        cam.up_direction = (0.0, 0.0, 1.0)
        cam.position = position
        cam.look_at = look_at

    def next_scene_with_work(self) -> int | None:
        """The next scene in the list (after this one) that still has unlabelled candidates and
        did not fail to load."""
        n = len(self.app.catalog)
        scenes = self.app.progress().scenes
        for step in range(1, n):
            i = (self.state.scene_index + step) % n
            if i in self.app.catalog.errors:
                continue
            total = scenes[i].candidates
            if total is None or scenes[i].done < total:
                return i
        return None

    def open_next_scene(self) -> None:
        """Open the next scene with work left (the "Next scene" button)."""
        while (index := self.next_scene_with_work()) is not None:
            if self.open_scene(index):
                return
        broken = [self.app.catalog.entries[i].name for i in sorted(self.app.catalog.errors)]
        skipped = f"; {len(broken)} scene(s) could not be loaded: {', '.join(broken)}" if broken else ""
        self.notify("All done", f"every scene's candidates are labelled{skipped}", error=bool(broken))

    # labelling ----------------------------------------------------------------------------------

    def label(self, label: str) -> None:
        """Label the selected candidate (F / X / S) and move on to the next one."""
        with self._lock:
            if self.grasps is None or self.session.selected is None:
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
            if self.session.finished:
                self.notify("Scene done", "every candidate in this queue is labelled: press 'Next scene'")
        self.app.labels_changed(decision.scene_id, self)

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
        text = text.strip().lower()
        if not text:
            return None
        pick = re.fullmatch(r"(?:pick\s*:?\s*|#)?([0-9]{1,15})", text)
        if pick:  # a robot attempt by its id (as the Picks tab lists it: #12)
            opened = self.gui.picks.open_pick(int(pick.group(1)))
            if opened:
                self.gui.go_to.value = ""
            return self.state.selected if opened else None
        if not re.fullmatch(r"[0-9a-f]{16}", text):
            self.notify("Go to", f"{text!r} is neither a candidate id (16 hex digits) nor a pick (#12)", error=True)
            return None
        candidate_id = hex_to_id(text)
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
        try:
            scene_id = self.app.book.store.candidate_scene(candidate_id)
        except BinpickError:
            return None
        return self.scene_index_of_scene(scene_id)

    def scene_index_of_scene(self, scene_id: str) -> int | None:
        """The catalog index of scene ``scene_id`` (loaded, or found by its recorded path)."""
        for i, sid in self.app.catalog.scene_ids.items():
            if sid == scene_id:
                return i
        try:
            record = self.app.book.store.scene(scene_id)
        except BinpickError:
            return None
        path = record.path.resolve()
        for i, entry in enumerate(self.app.catalog.entries):
            if entry.path is not None and entry.path.resolve() == path and entry.capture == record.capture:
                return i
        for i, entry in enumerate(self.app.catalog.entries):  # a reader's own choice of capture
            if entry.path is not None and entry.path.resolve() == path and entry.capture is None:
                return i
        return None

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

    def show_help(self) -> None:
        """The hotkeys in an overlay (key H, or the Keys button)."""
        with self.client.gui.add_modal("Keys") as modal:
            self.client.gui.add_markdown(self.gui.help_markdown())
            self.client.gui.add_button("Close").on_click(lambda _e: modal.close())
        self.help_modal = modal

    def next(self) -> None:
        with self._lock:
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

    # view options -------------------------------------------------------------------------------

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
        then in 3D (highlight, gripper, approach; the view turned to it). ``recolour``: redraw the
        candidates' colours too (a label changed), with the 3D part. ``move_view``: turn the view
        to it as a new scene, key C or leaving the view ask; False: the camera stays."""
        self.state.selected = self.session.selected
        with self.client.atomic():
            self._show_selection_panel()
        send_separately(self.client)
        with self.client.atomic():
            if recolour or self._recolour_due:  # with it, labels written elsewhere meanwhile
                self.redraw_candidates()
            self._show_selection_in_scene(move_view)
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
        g, c = self.grasps, self.grasps.candidates
        detail = g.detail(index, self.app.scorer)
        if detail.crops is None:
            return np.zeros((8, 8, 3), np.uint8)
        contacts = None
        jaw = 0.0
        if detail.image_to_crop is not None:
            A = detail.image_to_crop[0]
            contacts = c.contacts_uv[index].astype(np.float64) @ A[:, :2].T + A[:, 2]
            jaw = float(c.finger_px[index]) * float(np.linalg.norm(A[:, 0]))
        peak = None if detail.peak_crop is None else detail.peak_crop[0]
        return render_crop(detail.crops[0], contacts, jaw, peak)

    def in_view(self, point_world: np.ndarray, margin: float = IN_VIEW_MARGIN) -> bool:
        """True when ``point_world`` lies in the inner part of this client's view (``margin``: the
        fraction of the half-width and half-height that counts), in front of the camera."""
        cam = self.client.camera
        position = np.asarray(cam.position, np.float64)
        forward = np.asarray(cam.look_at, np.float64) - position
        if np.linalg.norm(forward) < 1e-9:
            return False
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(cam.up_direction, np.float64))
        if np.linalg.norm(right) < 1e-9:
            return False
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        rel = np.asarray(point_world, np.float64) - position
        depth = float(rel @ forward)
        if depth <= 1e-6:
            return False
        half_h = np.tan(float(cam.fov) / 2) * margin
        half_w = half_h * max(float(cam.aspect), 1e-3)
        return abs(float(rel @ right)) / depth <= half_w and abs(float(rel @ up)) / depth <= half_h

    def centre(self) -> None:
        """Key C: turn the view to the selected candidate and pull in to it."""
        with self._lock:
            self._centre_next = True
            self.show_selection()

    def turn_view_to(self, point_world: np.ndarray) -> None:
        """Turn this client's camera to ``point_world`` (pulled in to VIEW_DISTANCE_M at most).

        viser counts a client as connected once it has reported its camera, so the camera of
        every ClientView is known here.
        """
        x, y, z = (float(a) for a in point_world)
        self.state.camera_look_at = (x, y, z)
        cam = self.client.camera
        offset = np.asarray(cam.position) - point_world
        dist = float(np.linalg.norm(offset))
        if dist > VIEW_DISTANCE_M:
            cam.position = point_world + offset * (VIEW_DISTANCE_M / dist)
        cam.look_at = point_world

    def pan_view_to(self, point_world: np.ndarray) -> None:
        """Shift this client's camera so it looks at ``point_world`` from the same distance and angle."""
        x, y, z = (float(a) for a in point_world)
        self.state.camera_look_at = (x, y, z)
        cam = self.client.camera
        shift = np.asarray(point_world, np.float64) - np.asarray(cam.look_at, np.float64)
        cam.position = np.asarray(cam.position, np.float64) + shift
        cam.look_at = point_world

    def on_camera_update(self) -> None:
        """Just after connecting, the browser may still apply viser's initial camera after ours
        (two message streams): turn the view to the selection again until it sticks."""
        target = self.state.camera_look_at
        if target is None or time.monotonic() > self._settle_until:
            return
        if np.linalg.norm(np.asarray(self.client.camera.look_at) - target) > 1e-3:
            self.turn_view_to(np.asarray(target))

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
