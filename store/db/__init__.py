"""The binpick database (SQLite through sqlite-utils): scenes, candidates, label events and more.

Public surface::

    from store.db import LabelStore

    with LabelStore.open("labels.db") as store:           # creates + migrates; refuses newer schemas
        scene_id = store.add_scene(scene)                   # store.scene.Scene -> Scene.scene_id
        store.add_candidates(candidates)                    # idempotent upsert by the int64 ids
        ids = store.queue("ana", order="uncertain")         # next 50 ids to label
        event = store.append_label(ids[0], "feasible", "ana", model_version="m3")  # durable on return
        store.undo_last("ana")                              # appends an undo event
        store.current_labels(operator="ana")                # {candidate id: label}
        store.disagreements()                               # [Disagreement(candidate_id, scene_id, labels)]

Tables: ``scenes``, ``sampler_params``, ``candidates``, ``label_events`` (append-only; undo is an
appended event with ``label = 'undo'`` and ``undoes_event_id``), ``predictions``, ``models``,
``picks``, ``exports``. Views: ``effective_label_events``, ``operator_labels`` (current label per
candidate and operator), ``candidate_labels`` (overall label), ``label_disagreements``.

Durability and concurrency: WAL, ``synchronous=FULL``, ``BEGIN IMMEDIATE`` with a busy timeout
and bounded retries (:mod:`store.db.connection`); a ``LabelStore`` is safe to share between
threads, and several processes may use one file at once.

JSON Lines fields of ``import_labels`` / ``export_labels``: see :mod:`store.db.labels_io`.
Robot pick attempts (``import_picks``, ``pick_attempts``, ``set_pick_cause``, ``pick_stats``,
``robot_agreement``): see :mod:`store.db.picks` and its SQL :mod:`store.db.picks_sql`; the log
format is :mod:`store.picklog`.

``LabelStore`` is put together from one module per concern (scenes, candidates, labels, label
reads, leases, predictions, queue, models, picks, exports, stats; the table in
:mod:`store.db.store`). All of binpick's SQL lives in this package: other packages call methods.
"""

from store.db.connection import BATCH_PATIENCE, OPERATOR_PATIENCE, WritePatience
from store.db.errors import (
    ImportFormatError,
    LabelError,
    NotFoundError,
    SchemaVersionError,
    StoreBusyError,
    StoreError,
    StoreFullError,
)
from store.db.picks import PickBatch
from store.db.records import (
    DISPUTED,
    LABELS,
    SOURCES,
    UNDO,
    Disagreement,
    ExportRecord,
    ImportResult,
    Label,
    LabelEvent,
    ModelRecord,
    NewPick,
    PickAttempt,
    PickRecord,
    QueueOrder,
    RelinkResult,
    SceneRecord,
    Source,
)
from store.db.store import LabelStore

__all__ = [
    "BATCH_PATIENCE",
    "DISPUTED",
    "LABELS",
    "OPERATOR_PATIENCE",
    "SOURCES",
    "UNDO",
    "Disagreement",
    "ExportRecord",
    "ImportFormatError",
    "ImportResult",
    "Label",
    "LabelError",
    "LabelEvent",
    "LabelStore",
    "ModelRecord",
    "NewPick",
    "NotFoundError",
    "PickAttempt",
    "PickBatch",
    "PickRecord",
    "QueueOrder",
    "RelinkResult",
    "SceneRecord",
    "SchemaVersionError",
    "Source",
    "StoreBusyError",
    "StoreError",
    "StoreFullError",
    "WritePatience",
]
