"""The binpick app: one :class:`BinpickApp` per server, one :class:`ClientView` per browser client.

The app is the top of the viewer: it builds every client's view (:mod:`viewer.client_view`, whose
panel and tabs see the app through :class:`viewer.protocols.ServedApp`), watches the database for
labels written elsewhere and renews the open tabs' leases. :class:`AppConfig` (``viewer.config``)
and :class:`ClientView` are importable from here too.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
import uuid
from concurrent.futures import ThreadPoolExecutor

import viser

from annotator.catalog import SceneCatalog
from annotator.grasps import SceneGrasps, Scorer
from annotator.labels import LabelBook
from annotator.prefetch import Prefetcher
from annotator.progress import Progress, StoredCounts, progress_summary
from annotator.session import LabellingSession
from store.errors import BinpickError
from viewer.client_view import ClientView
from viewer.config import AppConfig
from viewer.frames import display_pose, transform
from viewer.model_control import ModelControl
from viewer.scene_view import scene_centre, scene_viewpoint

log = logging.getLogger("binpick.app")

#: how often the database is checked for labels written by other processes, seconds
WATCH_S = 0.25
#: how often the open tabs' leases are renewed, seconds (well inside store.db.store.LEASE_S)
RENEW_S = 10.0

__all__ = ["AppConfig", "BinpickApp", "ClientView"]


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
        #: the database's counts of the scenes not opened here (read again when labels change elsewhere)
        self.stored_counts = StoredCounts.read(self.book)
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
                    self.stored_counts = StoredCounts.read(self.book)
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

    def labels_changed(self, scene_id: str, source: object) -> None:
        """Another client labelled in ``scene_id``: recolour it everywhere else it is open."""
        with self._lock:
            others = [v for v in self.clients.values() if v is not source and v.scene_id == scene_id]
        for view in others:  # off the labelling client's thread: its next candidate comes first
            self._refresh_pool.submit(view.refresh_labels)

    def progress(self, session: LabellingSession | None = None) -> Progress:
        return progress_summary(self.catalog, self.book, self.config.target, session, self.stored_counts)
