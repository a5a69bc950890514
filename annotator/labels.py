"""The one place the app writes labels through, and the in-memory view of current labels.

:class:`LabelBook` wraps the SQLite :class:`store.db.LabelStore` (every write returns only after
the commit): the app's labels and undos, the leases of the shared queue, the Picks tab's cause
and note edits, and batch labels such as synthetic ground truth (``binpick db
label-from-ground-truth``: :meth:`LabelBook.record_scene`, :meth:`LabelBook.label_many`). It keeps, per scene, arrays of the overall current label, every operator's current
label and the latest label's source, so colouring, filtering and queueing stay vectorised and
never query the database per frame. It is shared by every client of one server and is
thread-safe (viser runs callbacks in a thread pool).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from annotator.queue import DISPUTED, FEASIBLE, INFEASIBLE, LABEL_CODES, NONE, SKIP
from store.candidates import Candidates
from store.db import LabelEvent, LabelStore, PickAttempt
from store.scene import Scene


@dataclass
class LabelState:
    """Current labels of one scene's candidates (index = candidate index in its ``Candidates``).

    ids: (N,) int64; codes: (N,) int8 overall label (``annotator.queue`` codes; disputed when
    operators disagree); by_operator: operator -> (N,) int8 that operator's current label;
    sources, operators: (N,) object, source and operator of the latest effective event ("" if none).
    """

    ids: np.ndarray
    codes: np.ndarray
    sources: np.ndarray
    operators: np.ndarray
    by_operator: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def empty(cls, ids: np.ndarray) -> LabelState:
        n = len(ids)
        return cls(np.asarray(ids, np.int64), np.zeros(n, np.int8), np.full(n, "", object), np.full(n, "", object))

    def operator_codes(self, operator: str) -> np.ndarray:
        """(N,) int8 ``operator``'s current labels (all NONE for an operator without labels here)."""
        codes = self.by_operator.get(operator)
        return codes if codes is not None else np.zeros(len(self.ids), np.int8)

    def counts(self) -> dict[str, int]:
        return {name: int((self.codes == code).sum()) for name, code in LABEL_CODES.items()}

    def index(self, candidate_id: int) -> int | None:
        hits = np.flatnonzero(self.ids == candidate_id)
        return int(hits[0]) if hits.size else None


def overall_code(codes: np.ndarray) -> int:
    """Overall label from operators' codes of one candidate: skips are no opinion (as the store)."""
    opinions = set(codes[(codes == FEASIBLE) | (codes == INFEASIBLE)].tolist())
    if len(opinions) > 1:
        return DISPUTED
    if opinions:
        return int(opinions.pop())
    return SKIP if np.any(codes == SKIP) else NONE


@dataclass(frozen=True)
class Written:
    """A label event as the app needs it back (from ``store.db.records.LabelEvent``)."""

    event_id: int
    candidate_id: int
    label: str
    operator: str
    created_at: str
    undoes_event_id: int | None = None


class LabelBook:
    """All label writes of the app, and the current labels of the scenes it has open."""

    def __init__(self, store: LabelStore, source: str = "human") -> None:
        self.store = store
        self.source = source
        self._lock = threading.RLock()
        self._states: dict[str, LabelState] = {}
        self._scene_of: dict[int, str] = {}
        self._data_version = store.data_version()
        self._last_event_id = store.last_event_id()

    # scenes ------------------------------------------------------------------------------------

    def register(
        self,
        scene: Scene,
        candidates: Candidates,
        predictions: dict[str, Any] | None = None,
        earlier: Candidates | None = None,
    ) -> LabelState:
        """Put a scene, its newly sampled candidates (and a model's scores) in the database; load
        the labels of those and of ``earlier`` (candidates already stored for the scene that this
        sampling did not find again, shown after them; :meth:`earlier_candidates`)."""
        with self._lock:
            self.store.add_scene(scene)
            self.store.add_candidates(candidates)  # re-sampled ones take the current sampler
            if predictions is not None:
                self.store.add_predictions(**predictions)
            ids = candidates.ids if earlier is None else np.concatenate([candidates.ids, earlier.ids])
            for cid in ids.tolist():
                self._scene_of[cid] = scene.scene_id
            self._states[scene.scene_id] = LabelState.empty(ids)
            return self.refresh(scene.scene_id)

    def add_predictions(self, model_version: str, ids: np.ndarray, scores: np.ndarray) -> None:
        """Store (replace) ``model_version``'s scores (N,) in [0, 1] of candidates ``ids`` (N,)
        int64 of a registered scene (another model's scores of a scene already shown)."""
        with self._lock:
            self.store.add_predictions(model_version=model_version, ids=ids, scores=scores)

    def record_scene(self, scene: Scene, candidates: Candidates) -> None:
        """Put a scene and its candidates in the database without opening it here (a batch labeller
        such as ``label-from-ground-truth``: no label state is loaded; :meth:`register` opens one)."""
        with self._lock:
            self.store.add_scene(scene)
            self.store.add_candidates(candidates)

    def earlier_candidates(self, scene: Scene, candidates: Candidates) -> Candidates | None:
        """The candidates stored for ``scene`` that are not among ``candidates`` (sampled before a
        change of sampler or guards; their labels stay attached), or None when there are none."""
        from store.db import NotFoundError

        try:
            stored = self.store.candidates_for_scene(scene.scene_id)
        except NotFoundError:
            return None
        missing = ~np.isin(stored.ids, candidates.ids)
        return stored.subset(np.flatnonzero(missing)) if missing.any() else None

    def scene_of(self, candidate_id: int) -> str | None:
        """The scene id of a candidate of a registered scene (None for any other)."""
        return self._scene_of.get(int(candidate_id))

    def state(self, scene_id: str) -> LabelState:
        return self._states[scene_id]

    def refresh(self, scene_id: str) -> LabelState:
        """Re-read a scene's current labels from the database (after another process wrote)."""
        with self._lock:
            state = LabelState.empty(self._states[scene_id].ids)
            pos = {cid: i for i, cid in enumerate(state.ids.tolist())}
            for cid, label in self.store.current_labels(scene_id).items():
                if cid in pos:
                    state.codes[pos[cid]] = LABEL_CODES.get(label, NONE)
            for operator in self.store.operators():
                labels = self.store.current_labels(scene_id, operator=operator)
                if not labels:
                    continue
                codes = np.zeros(len(state.ids), np.int8)
                for cid, label in labels.items():
                    if cid in pos:
                        codes[pos[cid]] = LABEL_CODES.get(label, NONE)
                state.by_operator[operator] = codes
            for cid, event in self.store.latest_events(scene_id).items():
                if cid in pos:
                    state.sources[pos[cid]], state.operators[pos[cid]] = event.source, event.operator
            self._states[scene_id] = state
            return state

    def _set_latest(self, state: LabelState, i: int, candidate_id: int) -> None:
        """Source and operator of the latest effective event of one candidate."""
        cancelled = set()
        latest: LabelEvent | None = None
        for event in reversed(self.store.events(candidate_id=candidate_id)):
            if event.undoes_event_id is not None:
                cancelled.add(event.undoes_event_id)
            elif event.id not in cancelled:
                latest = event
                break
        state.sources[i] = latest.source if latest else ""
        state.operators[i] = latest.operator if latest else ""

    # writes -------------------------------------------------------------------------------------

    def label(
        self, candidate_id: int, label: str, operator: str, model_version: str | None = None, note: str | None = None
    ) -> Written:
        """Append a label event; returns once it is committed, after updating the in-memory state."""
        with self._lock:
            event = self.store.append_label(
                int(candidate_id), label, operator, source=self.source, model_version=model_version, note=note
            )
            scene_id = self._scene_of.get(int(candidate_id))
            if scene_id is not None:
                state = self._states[scene_id]
                i = state.index(int(candidate_id))
                if i is not None:
                    if operator not in state.by_operator:
                        state.by_operator[operator] = np.zeros(len(state.ids), np.int8)
                    state.by_operator[operator][i] = LABEL_CODES[label]
                    state.codes[i] = overall_code(np.array([c[i] for c in state.by_operator.values()]))
                    state.sources[i], state.operators[i] = self.source, operator
            return _written(event)

    def label_many(
        self,
        candidate_ids: np.ndarray,
        labels: np.ndarray,
        operator: str,
        model_version: str | None = None,
    ) -> int:
        """Append one label event per candidate in one transaction (all or nothing), of this book's
        source (``synthetic`` for ground truth, under operator ``ground-truth``).

        candidate_ids: (N,) int64; labels: (N,) ``feasible`` / ``infeasible`` / ``skip``. The labels
        of registered scenes among them are re-read. Returns N.
        """
        with self._lock:
            written = self.store.append_labels(
                candidate_ids, labels, operator, source=self.source, model_version=model_version
            )
            if self._scene_of:
                ids = np.asarray(candidate_ids, np.int64).reshape(-1).tolist()
                for scene_id in sorted({self._scene_of[c] for c in ids if c in self._scene_of}):
                    self.refresh(scene_id)
            return written

    def undo(self, operator: str) -> Written | None:
        """Undo the operator's last label (an undo event is appended); None when nothing to undo."""
        with self._lock:
            return self._undone(self.store.undo_last(operator, source=self.source))

    def undo_event(self, event_id: int) -> Written | None:
        """Undo one event (a browser tab undoes only its own); None when it is already undone."""
        with self._lock:
            return self._undone(self.store.undo_event(event_id, source=self.source))

    def _undone(self, event: LabelEvent | None) -> Written | None:
        """Update the in-memory state after an undo event was committed."""
        with self._lock:
            if event is None:
                return None
            written = _written(event)
            scene_id = self._scene_of.get(written.candidate_id)
            if scene_id is not None:
                state = self._states[scene_id]
                i = state.index(written.candidate_id)
                if i is not None:
                    current = self.store.operator_labels(written.candidate_id)
                    for name, codes in state.by_operator.items():
                        codes[i] = LABEL_CODES.get(current.get(name, ""), NONE)
                    state.codes[i] = overall_code(np.array([c[i] for c in state.by_operator.values()]))
                    self._set_latest(state, i, written.candidate_id)
            return written

    # leases (the shared "anyone" queue) ----------------------------------------------------------

    def claim(self, candidate_ids: np.ndarray, holder: str) -> int | None:
        """Lease the first of ``candidate_ids`` nobody labelled or holds (see ``LabelStore.claim``)."""
        return self.store.claim(np.asarray(candidate_ids, np.int64).tolist(), holder)

    def renew(self, holders: list[str]) -> int:
        return self.store.renew(holders)

    def release(self, holder: str) -> None:
        self.store.release(holder)

    # robot pick attempts (the Picks tab) --------------------------------------------------------

    def set_pick_cause(self, pick_id: int, cause: str | None, operator: str) -> PickAttempt:
        """Set or correct the failure cause of attempt ``pick_id`` (by ``operator``); the robot's
        label of its grasp follows (:meth:`store.db.LabelStore.set_pick_cause`). The caller re-reads
        the labels of the attempt's scene."""
        with self._lock:
            return self.store.set_pick_cause(int(pick_id), cause, operator)

    def set_pick_note(self, pick_id: int, note: str | None) -> PickAttempt:
        """Replace the note of attempt ``pick_id`` (None or blank: no note)."""
        with self._lock:
            return self.store.set_pick_note(int(pick_id), note)

    # changes by other processes ---------------------------------------------------------------

    def changed_elsewhere(self) -> bool:
        """True once after another connection (a second server, an import) appended label events."""
        version = self.store.data_version()
        if version == self._data_version:
            return False
        self._data_version = version
        last = self.store.last_event_id()
        if last == self._last_event_id:
            return False
        self._last_event_id = last
        return True

    def refresh_all(self) -> list[str]:
        """Re-read the labels of every registered scene; returns their ids."""
        with self._lock:
            scene_ids = list(self._states)
            for scene_id in scene_ids:
                self.refresh(scene_id)
        return scene_ids

    # reads --------------------------------------------------------------------------------------

    def operators(self) -> list[str]:
        """Every operator with a current label in an open scene, sorted."""
        with self._lock:
            names = {name for s in self._states.values() for name, c in s.by_operator.items() if np.any(c != NONE)}
        return sorted(names)

    def stats(self, target: int) -> dict[str, Any]:
        """The store's statistics (label events by operator and source, progress to ``target``)."""
        return self.store.stats(target=target)


def _written(event: LabelEvent) -> Written:
    return Written(
        event_id=int(event.id),
        candidate_id=int(event.candidate_id),
        label=str(event.label),
        operator=str(event.operator),
        created_at=str(event.created_at),
        undoes_event_id=event.undoes_event_id,
    )
