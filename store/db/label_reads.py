"""Reading label events back: histories, current labels, disagreements, and what a retrain reads.

The views of the schema (``effective_label_events``, ``operator_labels``, ``candidate_labels``,
``label_disagreements``) define "current"; the per-scene reads repeat those definitions over one
scene's events only, which is much faster than filtering the views.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from store.db.core import StoreCore, where_equal
from store.db.records import DISPUTED, Disagreement, LabelEvent

EVENT_COLUMNS = (
    "id, candidate_id, label, operator, created_at, source, model_version, note, failure_cause, undoes_event_id"
)

#: one row of :meth:`LabelReadMixin.label_votes`: (candidate id, scene id, feasible votes,
#: infeasible votes, the feasible voters comma-separated by name, the infeasible voters, UTC ISO
#: time of the latest feasible vote ("" for none), of the latest infeasible vote, the voters'
#: distinct sources comma-separated).
VoteRow = tuple[int, str, int, int, str, str, str, str, str]


def event_of(row: Sequence[Any]) -> LabelEvent:
    """A ``label_events`` row (:data:`EVENT_COLUMNS`) as a :class:`LabelEvent`."""
    return LabelEvent(*row)


def latest_in_scene(columns: str, operator: str | None, group_by: str) -> str:
    """SQL selecting ``columns`` (then the ordering key) of the latest effective label event per
    ``group_by`` among the candidates of ``:scene`` (only ``:operator``'s when ``operator`` is given)."""
    return (
        f"SELECT {columns}, max(e.created_at || printf('%020d', e.id))"
        " FROM candidates c CROSS JOIN label_events e ON e.candidate_id = c.id"
        " WHERE c.scene_id = :scene AND +e.undoes_event_id IS NULL AND e.approach IS NOT '4dof'"
        + (" AND e.operator = :operator" if operator is not None else "")
        + " AND NOT EXISTS (SELECT 1 FROM label_events u WHERE u.undoes_event_id = e.id)"
        f" GROUP BY {group_by}"
    )


class LabelReadMixin(StoreCore):
    """:class:`store.db.LabelStore`'s label reads."""

    def data_version(self) -> int:
        """SQLite's ``data_version``: changes whenever another connection (process) commits."""
        with self._lock:
            return int(self._conn.execute("PRAGMA data_version").fetchone()[0])

    def last_event_id(self) -> int:
        """The id of the newest label event (0 for none): a change means labels changed."""
        return int(self._read("SELECT coalesce(max(id), 0) FROM label_events")[0][0])

    def event(self, event_id: int) -> LabelEvent:
        """The label event ``event_id``; raises :class:`NotFoundError`."""
        sql = f"SELECT {EVENT_COLUMNS} FROM label_events WHERE id = ?"
        return event_of(self._read_one(sql, (int(event_id),), f"label event {event_id}"))

    def events(self, candidate_id: int | None = None, operator: str | None = None) -> list[LabelEvent]:
        """The full history (undo events included), oldest first, optionally for one candidate/operator."""
        where, params = where_equal(
            ("candidate_id", None if candidate_id is None else int(candidate_id)), ("operator", operator)
        )
        rows = self._read(f"SELECT {EVENT_COLUMNS} FROM label_events {where} ORDER BY id", params)
        return [event_of(r) for r in rows]

    def recent_events(self, operator: str, limit: int = 10) -> list[LabelEvent]:
        """``operator``'s last ``limit`` effective labels (not undone, no undo events), newest first."""
        rows = self._read(
            f"SELECT {EVENT_COLUMNS} FROM effective_label_events WHERE operator = ? ORDER BY id DESC LIMIT ?",
            (operator, int(limit)),
        )
        return [event_of(r) for r in rows]

    def current_labels(self, scene_id: str | None = None, operator: str | None = None) -> dict[int, str]:
        """Candidate id -> current label, from the views over the events.

        With ``operator``: that operator's latest effective label (``feasible`` / ``infeasible`` /
        ``skip``). Without: the overall label combining every operator's current label, where skips
        are no opinion: ``feasible`` or ``infeasible`` when all opinions agree, ``disputed``
        (:data:`store.db.records.DISPUTED`) when they differ, ``skip`` when all operators skipped.
        Training should keep only ``feasible`` / ``infeasible``.
        """
        params = {"scene": scene_id, "operator": operator}
        if scene_id is None:
            if operator is None:
                return dict(self._read("SELECT candidate_id, label FROM candidate_labels", params))
            return dict(
                self._read("SELECT candidate_id, label FROM operator_labels WHERE operator = :operator", params)
            )
        # one scene: the same definitions as the views, over that scene's events only (fast)
        per_operator = latest_in_scene("e.candidate_id, e.operator, e.label", operator, "e.candidate_id, e.operator")
        if operator is not None:
            return {r[0]: r[2] for r in self._read(per_operator, params)}
        return dict(
            self._read(
                f"SELECT candidate_id, CASE WHEN sum(label = 'feasible') > 0 AND sum(label = 'infeasible') > 0"
                f" THEN '{DISPUTED}' WHEN sum(label = 'feasible') > 0 THEN 'feasible'"
                f" WHEN sum(label = 'infeasible') > 0 THEN 'infeasible' ELSE 'skip' END"
                f" FROM ({per_operator}) GROUP BY candidate_id",
                params,
            )
        )

    def latest_events(self, scene_id: str, operator: str | None = None) -> dict[int, LabelEvent]:
        """Candidate id -> its latest effective label event in ``scene_id`` (of any operator, or one).

        For showing who labelled a candidate last, from which source, with which model shown.
        """
        columns = ", ".join(f"e.{c.strip()}" for c in EVENT_COLUMNS.split(","))
        rows = self._read(
            latest_in_scene(columns, operator, "e.candidate_id"), {"scene": scene_id, "operator": operator}
        )
        return {r[1]: event_of(r[:-1]) for r in rows}

    def operator_labels(self, candidate_id: int) -> dict[str, str]:
        """Operator -> current label of one candidate (empty when nobody has labelled it)."""
        return dict(
            self._read("SELECT operator, label FROM operator_labels WHERE candidate_id = ?", (int(candidate_id),))
        )

    def disagreements(self, scene_id: str | None = None) -> list[Disagreement]:
        """Candidates whose operators' current labels differ (``feasible`` against ``infeasible``)."""
        where = "WHERE scene_id = ?" if scene_id else ""
        rows = self._read(
            f"SELECT candidate_id, scene_id, operator, label FROM label_disagreements {where}"
            " ORDER BY candidate_id, operator",
            (scene_id,) if scene_id else (),
        )
        grouped: dict[int, Disagreement] = {}
        for candidate_id, scene, operator, label in rows:
            grouped.setdefault(candidate_id, Disagreement(candidate_id, scene, {})).labels[operator] = label
        return list(grouped.values())

    def operators(self) -> list[str]:
        """Every operator who has appended a label event, sorted."""
        return [r[0] for r in self._read("SELECT DISTINCT operator FROM label_events ORDER BY operator")]

    def event_sources(self) -> list[str]:
        """Every source of a label event appended (undo events included), sorted."""
        return [r[0] for r in self._read("SELECT DISTINCT source FROM label_events ORDER BY source")]

    def label_votes(self, sources: Sequence[str], scene_id: str | None = None) -> list[VoteRow]:
        """Every operator's current label of each candidate, grouped per candidate (:data:`VoteRow`),
        counting only labels of ``sources`` (optionally of one scene); ordered by scene id, then
        candidate id. A candidate only skipped has a row with no votes.

        One query over the ``operator_labels`` view: what :func:`annotator.labelled_data.training_labels` reads.
        """
        marks = ", ".join("?" * len(sources))
        scene_filter = " AND c.scene_id = ?" if scene_id is not None else ""
        params: list[Any] = [*sources, *([scene_id] if scene_id is not None else [])]
        # ordered subquery: group_concat then lists operators in name order (SQLite 3.40 has no
        # ORDER BY inside group_concat)
        sql = (
            "SELECT candidate_id, scene_id, sum(label = 'feasible'), sum(label = 'infeasible'),"
            " coalesce(group_concat(CASE WHEN label = 'feasible' THEN operator END, ','), ''),"
            " coalesce(group_concat(CASE WHEN label = 'infeasible' THEN operator END, ','), ''),"
            " coalesce(max(CASE WHEN label = 'feasible' THEN created_at END), ''),"
            " coalesce(max(CASE WHEN label = 'infeasible' THEN created_at END), ''),"
            " group_concat(DISTINCT source)"
            " FROM (SELECT o.candidate_id, c.scene_id, o.operator, o.label, o.created_at, o.source"
            "       FROM operator_labels o JOIN candidates c ON c.id = o.candidate_id"
            f"      WHERE o.source IN ({marks}){scene_filter} ORDER BY o.candidate_id, o.operator)"
            " GROUP BY candidate_id ORDER BY scene_id, candidate_id"
        )
        return self._read(sql, params)
