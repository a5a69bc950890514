"""The app's model, one per server: which checkpoint scores now, a retrain in the background, and
switching between versions (the Model tab of every client shows and drives it).

A retrain started here runs in its own process (:class:`annotator.retrain_job.RetrainJob`, niced,
one torch thread) on the server's database, fine-tuning the model in use (or from scratch) into a
new folder under ``models_dir``; it is registered with its parent when it finishes. Switching
loads the new checkpoint and re-scores, in a background thread, the candidates of the scenes the
tabs have open (the same candidates: nothing is read or sampled again; their predictions are
stored under the new version), then every tab takes the new scores: its queue ("most uncertain
first") follows the new model and its overlays are redrawn, while its cloud, camera and selected
candidate stay. Switching back is the same with the model used before.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from annotator.labelled_data import LabelRule, training_labels
from annotator.lineage import latest_parent
from annotator.retrain import RetrainConfig, RetrainError, check_trainable, retrain_recipe
from annotator.retrain_job import RetrainJob
from store.db import SOURCES
from store.errors import BinpickError, ConfigError

if TYPE_CHECKING:
    from annotator.grasps import Scorer
    from viewer.model_host import ModelHost

log = logging.getLogger("binpick.app")

#: the Model tab's choices of which labels train, and the sources they stand for
LABEL_SOURCES: dict[str, tuple[str, ...]] = {
    "human + import": ("human", "import"),
    "synthetic": ("synthetic",),
    "robot": ("robot",),
    "all": tuple(SOURCES),
}
START_FROM = ("model in use", "scratch")
MAX_EPOCHS = 500


@dataclass(frozen=True)
class RetrainRequest:
    """What the Model tab asks for: epochs, which labels (a key of :data:`LABEL_SOURCES`), the
    disagreement rule, and whether to fine-tune the model in use or start from scratch."""

    epochs: int = 10
    labels: str = "human + import"
    disagreements: Literal["exclude", "majority"] = "exclude"
    start_from: str = "model in use"

    def __post_init__(self) -> None:
        if not (isinstance(self.epochs, int) and 1 <= self.epochs <= MAX_EPOCHS):
            raise ConfigError(f"retrain: epochs must be a whole number in [1, {MAX_EPOCHS}], got {self.epochs!r}")
        if self.labels not in LABEL_SOURCES:
            raise ConfigError(f"retrain: labels {self.labels!r}: choose one of {', '.join(LABEL_SOURCES)}")
        if self.start_from not in START_FROM:
            raise ConfigError(f"retrain: start from {self.start_from!r}: choose one of {', '.join(START_FROM)}")

    @property
    def scratch(self) -> bool:
        return self.start_from == "scratch"

    def rule(self) -> LabelRule:
        return LabelRule(sources=LABEL_SOURCES[self.labels], disagreements=self.disagreements)


def scorer_folder(scorer: Scorer) -> Path | None:
    """The checkpoint folder of a CNN scorer (None for the sampler's quality)."""
    model = getattr(scorer, "model", None)
    path = getattr(getattr(model, "checkpoint", None), "path", None)
    if path is None:
        return None
    path = Path(path)
    return path if path.is_dir() else path.parent


class ModelControl:
    """Retrains and model switches of one app; tabs subscribe with :meth:`subscribe`."""

    def __init__(self, app: ModelHost, models_dir: Path | None = None) -> None:
        self.app = app
        db = Path(str(app.book.store.path))
        self.models_dir = models_dir or (db.parent / "models")
        self.job: RetrainJob | None = None
        #: the model used before the last switch (the "switch back" target), and its scorer
        self.previous: Scorer | None = None
        self.switching = False
        self._listeners: list[Callable[[], None]] = []
        self._lock = threading.Lock()

    # what the tabs show -------------------------------------------------------------------------

    @property
    def scorer(self) -> Scorer:
        return self.app.scorer

    @property
    def folder(self) -> Path | None:
        """The checkpoint folder of the model in use (None: the sampler's quality, no model)."""
        return scorer_folder(self.app.scorer)

    def subscribe(self, listener: Callable[[], None]) -> None:
        """``listener()`` is called (from a background thread) whenever the job or the model changes."""
        with self._lock:
            self._listeners.append(listener)

    def unsubscribe(self, listener: Callable[[], None]) -> None:
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    def _changed(self, _event: Any = None) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for listener in listeners:
            try:
                listener()
            except Exception:  # a closed tab: the others still hear
                log.exception("updating a Model tab")

    def default_labels(self) -> str:
        """The Model tab's first choice of labels: people's, unless the database holds none of those
        but synthetic ground truth (``binpick db label-from-ground-truth``), then ``synthetic``."""
        present = set(self.app.book.store.event_sources())
        if not present & {"human", "import"} and "synthetic" in present:
            return "synthetic"
        return "human + import"

    @property
    def new_version_ready(self) -> Path | None:
        """The checkpoint a finished retrain wrote, when it is not the model in use."""
        job = self.job
        if job is None or job.state.status != "finished" or job.state.result is None:
            return None
        folder = Path(job.state.result["checkpoint"])
        return None if folder == self.folder else folder

    # retraining ---------------------------------------------------------------------------------

    def start_retrain(self, request: RetrainRequest) -> RetrainJob:
        """Start a retrain in the background; raises :class:`BinpickError` (one line) when it cannot
        start: one running already, too few labelled scenes, labels of one class, no parent."""
        if self.job is not None and not self.job.state.done:
            raise RetrainError("a retrain is running already: wait for it or cancel it")
        store = self.app.book.store
        parent = None if request.scratch else (self.folder or latest_parent(store))
        if parent is None and not request.scratch:
            raise RetrainError("no model to fine-tune (the app shows the sampler's quality): start from scratch")
        config = self._config(request)
        labels = training_labels(store, config.labels)
        check_trainable(labels, config.train.val_fraction, config.train.seed, store.path)
        out = self._new_folder()
        self.job = RetrainJob(store.path, out, parent, config, on_event=self._changed).start()
        self._changed()
        return self.job

    def _config(self, request: RetrainRequest) -> RetrainConfig:
        crop = getattr(getattr(self.app.scorer, "model", None), "crop", None)
        if request.scratch and crop is None:
            from model.crops import CropConfig

            crop = CropConfig.for_gripper(self.app.catalog.gripper.opening_max_m, size_px=48)
        return RetrainConfig(
            train=retrain_recipe(request.scratch, epochs=request.epochs),
            labels=request.rule(),
            scratch=request.scratch,
            crop=crop if request.scratch else None,
            gripper=self.app.catalog.gripper if request.scratch else None,
            score_all=False,  # the app re-scores what it shows when it switches (switch_to)
        )

    def _new_folder(self) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        for n in range(1000):
            out = self.models_dir / (f"m-{stamp}" if n == 0 else f"m-{stamp}-{n}")
            if not out.exists():
                return out
        raise RetrainError(f"{self.models_dir}: no free folder name for a new model")

    def cancel(self) -> None:
        """Cancel the running retrain (nothing is written); no-op when none runs."""
        if self.job is not None:
            self.job.cancel()

    def close(self) -> None:
        """Stop a running retrain (the server stops)."""
        if self.job is not None and not self.job.state.done:
            self.job.kill()

    # switching ----------------------------------------------------------------------------------

    def switch_to(self, folder: Path | str) -> threading.Thread:
        """Load checkpoint ``folder`` and score with it from now on (in a background thread, returned)."""

        def load() -> Scorer:
            from annotator.cnn_scorer import CnnScorer

            return CnnScorer.load(folder, self.app.catalog.gripper, getattr(self.app.scorer, "max_tilt_rad", None))

        return self._switch(load, f"model {Path(folder).name}")

    def switch_back(self) -> threading.Thread | None:
        """Score with the model used before the last switch again (None when there was none)."""
        previous = self.previous
        if previous is None:
            return None
        return self._switch(lambda: previous, "the previous model")

    def _switch(self, make: Callable[[], Scorer], what: str) -> threading.Thread:
        def work() -> None:
            try:
                self.use(make())
            except BinpickError as error:
                self.switching = False
                self._notify_all("Cannot switch model", f"{what}: {error}", error=True)
                self._changed()

        self.switching = True
        self._changed()
        thread = threading.Thread(target=work, name="switch-model", daemon=True)
        thread.start()
        return thread

    def use(self, scorer: Scorer) -> None:
        """Score with ``scorer``: the open scenes' candidates are re-scored first (labelling goes on
        with the old scores meanwhile), then every tab takes the new scores and queue in place
        (:meth:`viewer.client_view.ClientView.use_scorer`: the camera and the selection stay)."""
        app = self.app
        old = app.scorer
        app.catalog.set_scorer(scorer)
        views = app.ready_views()
        for index in sorted({v.state.scene_index for v in views}):  # a loop over open scenes
            try:
                app.catalog.get(index)  # re-scored with the new model; its predictions stored
            except BinpickError:
                continue  # the tab shows the error when it takes the new scores
        app.scorer = scorer
        self.previous = old
        for view in views:
            view.use_scorer(scorer)
        self.switching = False
        self._notify_all("Model switched", f"scores of {scorer.version or 'the sampler'} from now on")
        self._changed()

    def _notify_all(self, title: str, body: str, error: bool = False) -> None:
        for view in self.app.ready_views():
            view.notify(title, body, error=error)
