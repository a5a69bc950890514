"""SQL of the labelling queue orders (see :meth:`store.db.LabelStore.queue`).

Each query walks an index in the wanted order and stops after ``:limit`` rows that ``:operator``
has not labelled, so its cost grows with the candidates skipped, not with the table size.
Parameters: ``:operator``, ``:limit``, ``:scene`` (only where a scene filter is built in),
``:model_version``, ``:start``.
"""

from __future__ import annotations

#: true when ``:operator`` has an effective (not undone) label event on candidate ``{c}``.
_LABELLED = (
    "EXISTS (SELECT 1 FROM label_events e WHERE e.candidate_id = {c} AND e.operator = :operator"
    " AND e.undoes_event_id IS NULL"
    " AND NOT EXISTS (SELECT 1 FROM label_events u WHERE u.undoes_event_id = e.id))"
)


def by_prediction(order: str, scene_id: str | None) -> str:
    """Candidates with a prediction of ``:model_version``: nearest 0.5 (``uncertain``) or highest score."""
    key = "abs(p.score - 0.5), p.candidate_id" if order == "uncertain" else "p.score DESC, p.candidate_id"
    scene = " AND c.scene_id = :scene" if scene_id else ""
    join = " JOIN candidates c ON c.id = p.candidate_id" if scene_id else ""
    return (
        f"SELECT p.candidate_id FROM predictions p{join}"
        f" WHERE p.model_version = :model_version{scene} AND NOT {_LABELLED.format(c='p.candidate_id')}"
        f" ORDER BY {key} LIMIT :limit"
    )


def by_quality(scene_id: str | None) -> str:
    """Highest sampler quality first (all candidates, or one scene's)."""
    scene = "c.scene_id = :scene AND " if scene_id else ""
    return (
        f"SELECT c.id FROM candidates c WHERE {scene}NOT {_LABELLED.format(c='c.id')}"
        " ORDER BY c.quality DESC, c.id LIMIT :limit"
    )


def from_id(scene_id: str | None, wrapped: bool) -> str:
    """Id order from ``:start`` upwards, or (``wrapped``) from the smallest id up to ``:start``."""
    scene = " AND c.scene_id = :scene" if scene_id else ""
    span = "c.id < :start" if wrapped else "c.id >= :start"
    return (
        f"SELECT c.id FROM candidates c WHERE {span}{scene} AND NOT {_LABELLED.format(c='c.id')}"
        " ORDER BY c.id LIMIT :limit"
    )
