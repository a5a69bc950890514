"""SQL of the labelling queue orders (see :meth:`store.db.LabelStore.queue`).

Each query walks an index in the wanted order from a resume key ``(:k1, :k2)`` (inclusive) and
stops after ``:limit`` rows that ``:operator`` has not labelled, returning ``(id, key)`` rows.
Its cost grows with the labelled candidates it steps over, so the store remembers where the
labelled prefix of each queue ends (see ``LabelStore._prefix_queue``). Parameters:
``:operator``, ``:limit``, ``:k1``, ``:k2``, ``:scene``, ``:model_version``.
"""

from __future__ import annotations


def _labelled(c: str, overlap: bool) -> str:
    """True when candidate ``c`` has an effective (not undone) label event by ``:operator``.

    With ``overlap`` False: by anyone (each candidate goes to one operator).
    """
    who = " AND e.operator = :operator" if overlap else ""
    return (
        f"EXISTS (SELECT 1 FROM label_events e WHERE e.candidate_id = {c}{who}"
        " AND +e.undoes_event_id IS NULL"  # unary +: look up by (candidate, operator), not by the NULLs
        " AND e.approach IS NOT '4dof'"  # a robot's 4-DoF outcome is no label of the grasp
        " AND NOT EXISTS (SELECT 1 FROM label_events u WHERE u.undoes_event_id = e.id))"
    )


#: queue order -> ascending key column of the predictions table.
PREDICTION_KEYS = {"uncertain": "uncertainty", "score": "neg_score"}


def by_prediction(order: str, overlap: bool = True) -> str:
    """All candidates with a prediction of ``:model_version``, by ``PREDICTION_KEYS[order]``."""
    key = PREDICTION_KEYS[order]
    return (
        f"SELECT p.candidate_id, p.{key} FROM predictions p"
        f" WHERE p.model_version = :model_version AND (p.{key}, p.candidate_id) >= (:k1, :k2)"
        f" AND NOT {_labelled('p.candidate_id', overlap)}"
        f" ORDER BY p.{key}, p.candidate_id LIMIT :limit"
    )


def by_prediction_in_scene(order: str, overlap: bool = True) -> str:
    """Like :func:`by_prediction` within ``:scene``: the scene's few hundred rows are sorted, no walk."""
    key = PREDICTION_KEYS[order]
    return (
        f"SELECT c.id, p.{key} FROM candidates c CROSS JOIN predictions p"
        f" ON p.candidate_id = c.id AND p.model_version = :model_version"
        f" WHERE c.scene_id = :scene AND NOT {_labelled('c.id', overlap)}"
        f" ORDER BY p.{key}, c.id LIMIT :limit"
    )


def by_quality(scene_id: str | None, overlap: bool = True) -> str:
    """Highest sampler quality first (all candidates, or those of ``:scene``)."""
    scene = "c.scene_id = :scene AND " if scene_id else ""
    return (
        f"SELECT c.id, c.neg_quality FROM candidates c WHERE {scene}(c.neg_quality, c.id) >= (:k1, :k2)"
        f" AND NOT {_labelled('c.id', overlap)} ORDER BY c.neg_quality, c.id LIMIT :limit"
    )


def from_id(scene_id: str | None, wrapped: bool, overlap: bool = True) -> str:
    """Id order from ``:k2`` upwards, or (``wrapped``) from the smallest id up to ``:k2``."""
    scene = " AND c.scene_id = :scene" if scene_id else ""
    span = "c.id < :k2" if wrapped else "c.id >= :k2"
    return (
        f"SELECT c.id, c.id FROM candidates c WHERE {span}{scene} AND NOT {_labelled('c.id', overlap)}"
        " ORDER BY c.id LIMIT :limit"
    )
