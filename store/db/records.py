"""Typed rows that :class:`store.db.LabelStore` returns (plain frozen dataclasses, no ORM).

Times are UTC ISO-8601 strings with milliseconds and a ``Z`` suffix, e.g.
``"2026-12-14T01:17:11.123Z"``; they sort lexically in time order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

Label = Literal["feasible", "infeasible", "skip"]
Source = Literal["human", "robot", "import", "synthetic"]
QueueOrder = Literal["uncertain", "score", "random", "scene"]

#: the labels an operator can give; ``skip`` means "seen, no opinion".
LABELS: tuple[str, ...] = ("feasible", "infeasible", "skip")
#: who produced a label event.
SOURCES: tuple[str, ...] = ("human", "robot", "import", "synthetic")
#: the ``label`` column of an undo event (it is not a label an operator can give).
UNDO = "undo"
#: the overall label of a candidate whose operators disagree.
DISPUTED = "disputed"


@dataclass(frozen=True)
class LabelEvent:
    """One row of the append-only ``label_events`` table.

    id: event id (increasing in append order, never reused); candidate_id: int64 candidate id;
    label: ``feasible`` / ``infeasible`` / ``skip``, or ``undo`` for an undo event; operator: who;
    created_at: UTC ISO ms time; source: ``human`` / ``robot`` / ``import`` / ``synthetic``;
    model_version: the model whose prediction was shown when labelling (None if none);
    note, failure_cause: free text or None; undoes_event_id: for an undo event, the event it cancels.
    """

    id: int
    candidate_id: int
    label: str
    operator: str
    created_at: str
    source: str
    model_version: str | None = None
    note: str | None = None
    failure_cause: str | None = None
    undoes_event_id: int | None = None


@dataclass(frozen=True)
class SceneRecord:
    """One row of ``scenes``: where the scene file is and what it is.

    scene_id: ``Scene.scene_id``; path: last known location; format: reader name; content_hash:
    sha256 hex of the scene's bytes; capture: capture name in a multi-capture file or None;
    camera: ``Camera.to_dict()``; width, height: pixels; size_bytes: file size when the path is a
    file (speeds up relink), else None; added_at: UTC ISO ms.
    """

    scene_id: str
    path: Path
    format: str
    content_hash: str
    capture: str | None
    camera: dict[str, Any]
    width: int
    height: int
    size_bytes: int | None
    added_at: str


@dataclass(frozen=True)
class Disagreement:
    """A candidate whose operators' current labels differ (skips are not counted as opinions).

    labels: operator -> current label (``feasible`` / ``infeasible``), only operators with an opinion.
    """

    candidate_id: int
    scene_id: str
    labels: dict[str, str]


@dataclass(frozen=True)
class ModelRecord:
    """One row of ``models``: a trained checkpoint.

    version: unique name; checkpoint_path; sha256 of the checkpoint file; config and metrics:
    JSON-able dicts; parent_version: the model it was fine-tuned from, or None; created_at: UTC ISO ms.
    """

    version: str
    checkpoint_path: str
    sha256: str
    config: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    parent_version: str | None = None
    created_at: str = ""


@dataclass(frozen=True)
class PickRecord:
    """One robot pick attempt: which candidate, chosen by which model, and what happened."""

    id: int
    candidate_id: int
    model_version: str | None
    success: bool
    failure_cause: str | None
    created_at: str
    notes: str | None


@dataclass(frozen=True)
class ExportRecord:
    """One row of ``exports``: what was written where, how many items, and its sha256."""

    id: int
    what: str
    path: str
    sha256: str
    count: int
    created_at: str


@dataclass(frozen=True)
class RelinkResult:
    """A scene found again at ``new_path`` (its file had moved from ``old_path``)."""

    scene_id: str
    old_path: Path
    new_path: Path


@dataclass(frozen=True)
class ImportResult:
    """What :meth:`LabelStore.import_labels` did: events added, identical events already present."""

    source: str
    imported: int
    duplicates: int


@dataclass(frozen=True)
class PickAttempt:
    """One imported pick-log line as stored in ``picks`` (see :mod:`store.db.picks`).

    candidate_id: the executed candidate (int64); T_camera_gripper: (4, 4) float64 the logged
    pose, camera frame, metres (None when the line named a candidate: the app draws its pose);
    width_m: the logged opening at the contacts (None: the candidate's); approach: ``6dof`` /
    ``4dof``; matched: the logged pose was matched to a stored candidate (False: a candidate of
    source ``pick`` was made for it; None for rows not imported from a log); record: the log
    line as read (unknown keys kept); label_event_id: the robot's label event for it (None when
    the outcome gives no label); notes: the operator's note; cause_set_by: who set or corrected
    ``failure_cause`` in the app (None: as logged).
    """

    id: int
    candidate_id: int
    scene_id: str | None
    success: bool
    failure_cause: str | None
    created_at: str
    model_version: str | None
    approach: str
    T_camera_gripper: Any
    width_m: float | None
    width_at_close_m: float | None
    attempt: str | None
    cycle: str | None
    matched: bool | None
    record: dict[str, Any]
    log_path: str | None
    log_line: int | None
    label_event_id: int | None
    notes: str | None
    cause_set_by: str | None


@dataclass(frozen=True)
class NewPick:
    """A pick-log line ready to be stored (:meth:`store.db.LabelStore.import_picks`).

    key: the import key (a re-import of the same line adds nothing); robot_label: the label event
    it gives (``feasible`` / ``infeasible``) or None; the rest as :class:`PickAttempt`, with
    ``T_camera_gripper`` as a list of 16 floats (rows) or None.
    """

    key: str
    scene_id: str
    candidate_id: int
    success: bool
    failure_cause: str | None
    created_at: str
    model_version: str | None
    approach: str
    T_camera_gripper: list[float] | None
    width_m: float | None
    width_at_close_m: float | None
    attempt: str | None
    cycle: str | None
    matched: bool
    record: str
    log_path: str
    log_line: int
    robot_label: str | None
