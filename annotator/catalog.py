"""The scenes an app serves: their files, loaded on demand into :class:`SceneGrasps` (cached).

Reading, sampling and scoring sit behind plain callables, so tests hand in scenes made in memory
and the command line hands in ``store.read``, ``model.sampling`` and ``model.inference``.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from annotator.grasps import ReportingSampler, Sampler, SceneGrasps, Scorer, build_scene_grasps
from annotator.labels import LabelBook
from model.gripper import Gripper
from store.db import StoreBusyError
from store.errors import BinpickError
from store.scene import Scene

#: reads a scene file; called as ``reader(path)``, or ``reader(path, capture)`` for an entry naming a capture
SceneReader = Callable[..., Scene]

log = logging.getLogger("binpick.catalog")


@dataclass(frozen=True)
class SceneEntry:
    """One item of the scene list: a file (and a capture inside it), or a scene made in memory."""

    name: str
    path: Path | None = None
    scene: Scene | None = None
    #: the capture inside a multi-capture file camera (its base name), read with the catalog's
    #: ``capture_reader``; None: the reader's own choice
    capture: str | None = None


class SceneCatalog:
    """Scene list plus a small cache of loaded scenes (scene -> candidates -> scores -> database)."""

    def __init__(
        self,
        entries: list[SceneEntry],
        reader: SceneReader | None,
        sampler: Sampler,
        scorer: Scorer,
        gripper: Gripper,
        book: LabelBook,
        cache_size: int = 4,
    ) -> None:
        if not entries:
            raise BinpickError("no scenes to serve")
        self.entries = entries
        self.reader = reader
        self.sampler = sampler
        self.scorer = scorer
        self.gripper = gripper
        self.book = book
        self.cache_size = cache_size
        self._cache: OrderedDict[int, SceneGrasps] = OrderedDict()
        self._lock = threading.Lock()
        self._loading: dict[int, threading.Lock] = {i: threading.Lock() for i in range(len(entries))}
        self.errors: dict[int, str] = {}
        #: candidates per scene once loaded (for the scene list's progress)
        self.sizes: dict[int, int] = {}
        #: scene id per scene once loaded (its labels stay in the LabelBook after the cache drops it)
        self.scene_ids: dict[int, str] = {}

    def __len__(self) -> int:
        return len(self.entries)

    def names(self) -> list[str]:
        return [e.name for e in self.entries]

    def is_loaded(self, index: int) -> bool:
        return index in self._cache

    def get(self, index: int) -> SceneGrasps:
        """Scene ``index`` scored by the catalog's scorer; raises BinpickError on a bad file.

        Loaded on first use (read, sampled, scored, put in the database); then from the cache. A
        cached scene scored by an earlier scorer (before :meth:`set_scorer`) is re-scored, not
        loaded again: the same scene and candidates with the new scores (stored in the database).
        """
        with self._lock:
            cached = self._cache.get(index)
            if cached is not None and self._scored_now(cached):
                self._cache.move_to_end(index)
                return cached
        with self._loading[index]:  # one loader per scene; a second caller waits for it
            with self._lock:
                cached = self._cache.get(index)
                if cached is not None and self._scored_now(cached):
                    return cached
            if cached is not None:
                grasps = self._rescore(cached)
            else:
                try:
                    grasps = self._load(self.entries[index])
                except StoreBusyError:  # the database, not the scene: opening it again may work
                    raise
                except BinpickError as error:
                    self.errors[index] = str(error)
                    raise
            with self._lock:
                self._cache[index] = grasps
                self._cache.move_to_end(index)
                self.sizes[index] = len(grasps)
                self.scene_ids[index] = grasps.scene_id
                while len(self._cache) > self.cache_size:
                    self._cache.popitem(last=False)
            return grasps

    def set_scorer(self, scorer: Scorer) -> None:
        """Score with ``scorer`` from now on. Cached scenes stay and are re-scored when next asked
        for (:meth:`get`): their scene and candidates do not change with the model."""
        with self._lock:
            self.scorer = scorer

    def _scored_now(self, grasps: SceneGrasps) -> bool:
        """Whether ``grasps`` carries the current scorer's scores (the same model version)."""
        return grasps.model_version == self.scorer.version

    def _rescore(self, grasps: SceneGrasps) -> SceneGrasps:
        """``grasps`` scored by the current scorer, its scores stored under its model version.

        A failed write of the scores (a full disk, a locked database) is logged, not raised: the
        scores are shown all the same, and the next load stores them.
        """
        rescored = grasps.rescored(self.scorer)
        predictions = _predictions(rescored)
        if predictions is not None:
            try:
                self.book.add_predictions(**predictions)
            except BinpickError as error:
                log.warning("%s: scores of %s not stored: %s", grasps.scene_id, rescored.model_version, error)
        return rescored

    def prefetch(self, index: int) -> None:
        """Load scene ``index`` in a background thread (errors are kept in ``errors``)."""
        if not 0 <= index < len(self.entries) or index in self._cache or index in self.errors:
            return

        def work() -> None:
            try:
                self.get(index)
            except Exception:  # background work: a bad file is reported when the scene is opened
                pass

        threading.Thread(target=work, name=f"prefetch-{index}", daemon=True).start()

    def _load(self, entry: SceneEntry) -> SceneGrasps:
        scene = entry.scene
        if scene is None:
            if self.reader is None or entry.path is None:
                raise BinpickError(f"{entry.name}: no reader for this scene")
            scene = self.reader(entry.path) if entry.capture is None else self.reader(entry.path, entry.capture)
        if isinstance(self.sampler, ReportingSampler):
            candidates, guards = self.sampler.sample_with_report(scene)
        else:
            candidates, guards = self.sampler(scene), None
        # candidates stored from an earlier sampling (another sampler or guard) stay, after the new ones
        earlier = self.book.earlier_candidates(scene, candidates)
        shown = candidates if earlier is None else candidates.concat(earlier)
        grasps = build_scene_grasps(scene, shown, self.scorer, self.gripper, guards)
        self.book.register(scene, candidates, _predictions(grasps), earlier=earlier)
        return grasps


def _predictions(grasps: SceneGrasps) -> dict[str, Any] | None:
    """Arguments of ``LabelStore.add_predictions`` for a CNN's scores (None for sampler quality)."""
    if grasps.model_version is None:
        return None
    return {
        "model_version": grasps.model_version,
        "ids": grasps.candidates.ids,
        "scores": grasps.scores,
    }
