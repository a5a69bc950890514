"""A labelling session: one operator (one browser client) working through a queue on one scene.

Labels go through the shared :class:`annotator.labels.LabelBook`; each session keeps its own
queue, its own place in it and its own list of recent decisions, so several operators label at
once without stepping on each other.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from annotator.grasps import SceneGrasps, Scorer
from annotator.labels import LabelBook, LabelState, Written
from annotator.queue import LABEL_FILTERS, NONE, CandidateFilter, queue_indices
from store.errors import BinpickError, ConfigError
from store.operators import check_operator

log = logging.getLogger("binpick.session")

RECENT = 10
#: the labelling rate is shown once this session has this many labels, spread over this long (s):
#: fewer, or a quick burst, say nothing about an hour's work
RATE_MIN_LABELS = 20
RATE_MIN_SPAN_S = 120.0
#: "anyone": the queue moves past candidates somebody labelled (operators split the work);
#: "me": only past my own labels (several operators label the same grasps, for agreement)
SKIP_LABELLED_BY = ("anyone", "me")
ACTIONS = ("feasible", "infeasible", "skip")


class NoOperatorError(ConfigError):
    """Labelling was asked for with no operator name entered."""


class NothingToUndo(ConfigError):
    """This session has no label of its own left to undo."""


@dataclass(frozen=True)
class Decisions:
    """A session's decisions (:mod:`annotator.progress`): candidates whose current label it wrote,
    feasible / infeasible (``labels``) or skip (``skips``)."""

    labels: int = 0
    skips: int = 0


@dataclass(frozen=True)
class Decision:
    """One label this session gave (shown in the recent list; editable)."""

    event_id: int
    candidate_id: int
    scene_id: str
    index: int
    label: str
    created_at: str
    at_s: float
    flag: str | None = None


class LabellingSession:
    """Queue, position, labelling and undo for one operator on the currently open scene."""

    def __init__(
        self,
        book: LabelBook,
        scorer: Scorer,
        operator: str,
        order: str = "uncertain",
        candidate_filter: CandidateFilter | None = None,
        seed: int = 0,
        skip_labelled_by: str = "anyone",
        lease_holder: str | None = None,
    ) -> None:
        self.book = book
        #: with a holder, "anyone" mode leases each served candidate in the database (several tabs
        #: and server processes never get the same one); None: no leases (one tab alone)
        self.lease_holder = lease_holder
        self.skip_labelled_by = skip_labelled_by
        self.scorer = scorer
        self.operator = check_operator(operator) if operator.strip() else ""
        self.order = order
        self.filter = candidate_filter or CandidateFilter()
        self.seed = seed
        self.grasps: SceneGrasps | None = None
        self.queue = np.zeros(0, np.int64)
        self.position = 0
        self.selected: int | None = None
        self.recent: deque[Decision] = deque(maxlen=RECENT)
        self.label_times: deque[float] = deque(maxlen=50)
        self.labels_given = 0
        #: ids of the label events this session wrote, oldest first (undo walks them back)
        self.written: list[int] = []
        #: event id -> (candidate id, label) of the events in ``written``
        self._written_labels: dict[int, tuple[int, str]] = {}

    # scene and queue -----------------------------------------------------------------------------

    @property
    def labels(self) -> LabelState:
        assert self.grasps is not None
        return self.book.state(self.grasps.scene_id)

    def open_scene(self, grasps: SceneGrasps) -> int | None:
        """Work on ``grasps``; selects the first candidate of the queue (returned, or None)."""
        self.grasps = grasps
        self.selected = None
        self.rebuild_queue()
        self.position = -1
        first = self.next()
        if first is None and self.leasing:
            self.selected = None  # the rest is labelled or leased to other tabs
            return None
        return first if first is not None else self._select_position(0)

    def rescore(self, grasps: SceneGrasps) -> None:
        """The open scene's candidates with another model's scores (the same candidates, in the
        same order): the queue is rebuilt in the new order; the selected candidate, its lease and
        the recent decisions stay."""
        if self.grasps is None or grasps.scene_id != self.grasps.scene_id or len(grasps) != len(self.grasps):
            raise ValueError("rescore: not the candidates of the open scene")
        self.grasps = grasps
        self.rebuild_queue(keep_selection=True)

    def _first(self) -> int | None:
        """Select the head of a rebuilt queue (with leases: the first candidate free for this tab)."""
        if not self.leasing:
            return self._select_position(0)
        self.position = -1
        first = self.next()
        if first is None:
            self.selected = None
        return first

    def rebuild_queue(self, keep_selection: bool = True) -> None:
        """Recompute the queue after a change of order or filter."""
        if self.grasps is None:
            return
        s = self.labels
        self.queue = queue_indices(
            self.grasps.scores,
            s.codes,
            s.sources,
            s.operator_codes(self.filter.operator),
            self.order,
            self.filter,
            self.seed,
            self.grasps.candidates.ids,
        )
        self.position = 0
        if keep_selection and self.selected is not None:
            hits = np.flatnonzero(self.queue == self.selected)
            if hits.size:
                self.position = int(hits[0])

    def set_order(self, order: str) -> int | None:
        self.order = order
        self.rebuild_queue(keep_selection=False)
        return self._first()

    def set_filter(self, candidate_filter: CandidateFilter) -> int | None:
        self.filter = candidate_filter
        self.rebuild_queue()
        if self.selected is not None and np.any(self.queue == self.selected):
            return self.selected
        return self._first()

    def set_operator(self, operator: str) -> None:
        """Label as ``operator`` from now on; an empty name blocks labelling until one is given."""
        self.operator = check_operator(operator) if operator.strip() else ""

    def require_operator(self) -> str:
        if not self.operator:
            raise NoOperatorError(
                "enter your name in the Operator field (Label tab) first: every label is written under it"
            )
        return self.operator

    def visible_mask(self) -> np.ndarray:
        """(N,) bool: candidates that pass this session's filter."""
        assert self.grasps is not None
        s = self.labels
        ops = s.operator_codes(self.filter.operator)
        return self.filter.mask(self.grasps.scores, s.codes, s.sources, ops, self.grasps.candidates.ids)

    # navigation ---------------------------------------------------------------------------------

    def _select_position(self, position: int) -> int | None:
        if not len(self.queue):
            self.selected = None
            return None
        self.position = int(np.clip(position, 0, len(self.queue) - 1))
        self.selected = int(self.queue[self.position])
        return self.selected

    def next(self) -> int | None:
        """Move to the next queued candidate; in the unlabelled queue, one nobody has labelled meanwhile."""
        if not len(self.queue):
            return None
        start = self.position + 1
        if NONE in LABEL_FILTERS[self.filter.label]:
            # skip what others labelled meanwhile; wrap round to ones passed over with N
            order = np.roll(np.arange(len(self.queue)), -start)
            free = order[self.pending_codes()[self.queue[order]] == NONE]
            if self.leasing:  # the candidate shown is leased: never one another tab is on
                assert self.grasps is not None and self.lease_holder is not None
                ids = self.grasps.candidates.ids[self.queue[free]]
                try:
                    got = self.book.claim(ids, self.lease_holder) if free.size else None
                except BinpickError as error:  # a full or locked database: serve it unleased
                    log.warning("lease for %s not taken: %s", self.lease_holder, error)
                    got = int(ids[0]) if free.size else None
                if got is None:
                    self.selected = None
                    return None
                return self._select_position(int(free[int(np.flatnonzero(ids == got)[0])]))
            return self._select_position(int(free[0])) if free.size else None
        return self._select_position(min(start, len(self.queue) - 1))

    def upcoming(self, n: int) -> np.ndarray:
        """(<= n,) int64 candidate indices the next key presses (label, N) will likely select, in
        order: in the unlabelled queue the next ones still to label after this position (another
        tab may hold the first of them), else the next queue positions."""
        if not len(self.queue) or n <= 0:
            return np.zeros(0, np.int64)
        order = np.roll(np.arange(len(self.queue)), -(self.position + 1))
        if NONE in LABEL_FILTERS[self.filter.label]:
            order = order[self.pending_codes()[self.queue[order]] == NONE]
        indices = self.queue[order]
        return indices[indices != self.selected][:n].astype(np.int64)

    @property
    def leasing(self) -> bool:
        """True when this session's served candidates are leased (the shared "anyone" queue)."""
        return self.lease_holder is not None and self.skip_labelled_by == "anyone"

    def previous(self) -> int | None:
        return self._select_position(self.position - 1)

    def select(self, index: int) -> int:
        """Select a candidate by its index (a click in 3D); its queue position is kept when queued."""
        assert self.grasps is not None
        if not 0 <= index < len(self.grasps):
            raise ValueError(f"index: {index} outside 0..{len(self.grasps) - 1}")
        self.selected = int(index)
        if self.leasing and self.pending_codes()[index] == NONE:
            assert self.lease_holder is not None  # hold it if free; else another tab is on it
            try:
                self.book.claim(self.grasps.candidates.ids[index : index + 1], self.lease_holder)
            except BinpickError as error:
                log.warning("lease for %s not taken: %s", self.lease_holder, error)
        hits = np.flatnonzero(self.queue == index)
        if hits.size:
            self.position = int(hits[0])
        return self.selected

    @property
    def finished(self) -> bool:
        """True when the unlabelled queue has nothing left to label."""
        if self.grasps is None:
            return True
        return not bool(np.any(self.pending_codes()[self.queue] == NONE)) if len(self.queue) else True

    @property
    def scene_finished(self) -> bool:
        """True when the queue serves unlabelled candidates and none is left in this scene (a review
        queue of labelled candidates never finishes a scene)."""
        return NONE in LABEL_FILTERS[self.filter.label] and self.finished

    def pending_codes(self) -> np.ndarray:
        """(N,) label codes that decide what is still to label: anyone's labels, or only mine."""
        s = self.labels
        return s.codes if self.skip_labelled_by == "anyone" else s.operator_codes(self.operator)

    def set_skip_labelled_by(self, who: str) -> None:
        if who not in SKIP_LABELLED_BY:
            raise ConfigError(f"skip labelled by {who!r}: choose one of {', '.join(SKIP_LABELLED_BY)}")
        if who == self.skip_labelled_by:
            return
        self.skip_labelled_by = who
        if who != "anyone" and self.lease_holder is not None:
            self.book.release(self.lease_holder)
        if self.grasps is not None:
            self._first()  # the head of the queue as the new rule sees it

    # labelling ----------------------------------------------------------------------------------

    def label(self, label: str, index: int | None = None, advance: bool = True, note: str | None = None) -> Decision:
        """Label the selected candidate (or ``index``); then move to the next one."""
        if label not in ACTIONS:
            raise ConfigError(f"label {label!r}: choose one of {', '.join(ACTIONS)}")
        assert self.grasps is not None
        index = self.selected if index is None else index
        if index is None:
            raise ConfigError("nothing selected to label")
        operator = self.require_operator()
        candidate_id = int(self.grasps.candidates.ids[index])
        written = self.book.label(candidate_id, label, operator, model_version=self.grasps.model_version, note=note)
        self.written.append(written.event_id)
        self._written_labels[written.event_id] = (candidate_id, label)
        flag = self.grasps.hints(index, self.scorer).contradiction(label)
        decision = Decision(
            written.event_id, candidate_id, self.grasps.scene_id, index, label, written.created_at, time.time(), flag
        )
        self._remember(decision)
        self.labels_given += 1
        self.label_times.append(decision.at_s)
        if advance and index == self.selected:
            self.next()
        return decision

    def relabel(self, event_id: int, label: str) -> Decision:
        """Change one of the recent decisions: a new event for the same candidate, selected again."""
        old = next((d for d in self.recent if d.event_id == event_id), None)
        if old is None:
            raise ConfigError(f"decision {event_id} is not among the last {RECENT}")
        if self.grasps is None or old.scene_id != self.grasps.scene_id:
            raise ConfigError("that decision belongs to another scene; open it first")
        self.recent.remove(old)
        decision = self.label(label, index=old.index, advance=False)
        self.select(old.index)
        return decision

    def undo(self) -> Written:
        """Undo this session's last label still in effect and go back to its candidate.

        Only events this session (browser tab) wrote are undone, never another tab's, even one
        labelling under the same name. Returns the undo event (``undoes_event_id`` is the undone
        label); raises :class:`NothingToUndo` when this session has nothing left to undo.
        """
        self.require_operator()
        written = None
        while self.written and written is None:
            written = self.book.undo_event(self.written.pop())
        if written is None:
            raise NothingToUndo("this tab has no label of its own left to undo")
        undone = next((d for d in self.recent if d.event_id == written.undoes_event_id), None)
        if undone is not None:
            self.recent.remove(undone)
        if self.grasps is not None:
            index = self.grasps.index_of(written.candidate_id)
            if index is not None:
                self.select(index)
        return written

    def _remember(self, decision: Decision) -> None:
        """The newest decision first; an earlier one of the same candidate is superseded: gone."""
        for old in [d for d in self.recent if d.candidate_id == decision.candidate_id]:
            self.recent.remove(old)
        self.recent.appendleft(decision)

    def decisions(self) -> Decisions:
        """This session's decisions: per candidate, the newest label it wrote that is not undone."""
        current: dict[int, str] = {}
        for event_id in self.written:
            entry = self._written_labels.get(event_id)
            if entry is not None:
                current[entry[0]] = entry[1]
        skips = sum(1 for label in current.values() if label == "skip")
        return Decisions(len(current) - skips, skips)

    def rate_per_hour(self) -> float:
        """Labels per hour over this session's recent labels; 0 (not known) before RATE_MIN_LABELS
        labels spread over RATE_MIN_SPAN_S."""
        if len(self.label_times) < RATE_MIN_LABELS:
            return 0.0
        if self.label_times[-1] - self.label_times[0] < RATE_MIN_SPAN_S:
            return 0.0
        span = self.label_times[-1] - self.label_times[0]
        return 3600.0 * (len(self.label_times) - 1) / span if span > 0 else 0.0
