"""``LabelStore``: the one place through which binpick reads and writes its SQLite database.

One ``LabelStore`` holds one connection, guarded by a lock, so the app may call it from any
thread; several processes may open the same file at once (see :mod:`store.db.connection`).
Every write method returns only after its transaction has been committed durably.

The class is put together from one part per concern, each a mixin over :class:`StoreCore`
(the connection, its lock, ``_read`` / ``_write``, opening and closing):

=================================================  =============================================
:class:`~store.db.scenes.SceneMixin`               scenes, moved files (``relink``)
:class:`~store.db.candidates.CandidateMixin`       candidates and their sampler parameters
:class:`~store.db.labels.LabelMixin`               appending label events, undo
:class:`~store.db.label_reads.LabelReadMixin`      histories, current labels, disagreements
:class:`~store.db.leases.LeaseMixin`               leases of the shared queue
:class:`~store.db.predictions.PredictionMixin`     model scores of candidates
:class:`~store.db.queue.QueueMixin`                the labelling queue
:class:`~store.db.models.ModelMixin`               trained models
:class:`~store.db.picks.PickMixin`                 robot pick attempts
:class:`~store.db.exports.ExportMixin`             JSON Lines import / export, export records
:class:`~store.db.stats.StatsMixin`                ``binpick db stats``
=================================================  =============================================

Every SQL statement of binpick is in :mod:`store.db`; code outside it calls these methods.
"""

from __future__ import annotations

from store.db.candidates import GEOMETRY_COLUMNS, CandidateMixin
from store.db.core import StoreCore
from store.db.exports import ExportMixin
from store.db.label_reads import LabelReadMixin
from store.db.labels import LabelMixin, check_label_fields
from store.db.leases import CLAIM_CHUNK, LEASE_S, LeaseMixin
from store.db.models import ModelMixin
from store.db.picks import PickMixin
from store.db.predictions import PredictionMixin
from store.db.queue import QueueMixin
from store.db.scenes import SceneMixin
from store.db.stats import StatsMixin

__all__ = ["CLAIM_CHUNK", "GEOMETRY_COLUMNS", "LEASE_S", "LabelStore", "StoreCore", "check_label_fields"]


class LabelStore(
    QueueMixin,
    PredictionMixin,
    CandidateMixin,
    SceneMixin,
    LabelMixin,
    LabelReadMixin,
    LeaseMixin,
    ModelMixin,
    PickMixin,
    ExportMixin,
    StatsMixin,
    StoreCore,
):
    """The binpick database: scenes, candidates, label events, predictions, models, picks, exports.

    Open with :meth:`open` (creates and migrates the file) and close with :meth:`close` or a
    ``with`` block. Candidate ids are the int64 :attr:`Candidates.ids`; scene ids are
    :attr:`Scene.scene_id`.
    """
