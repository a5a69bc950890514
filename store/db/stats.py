"""The counts of ``binpick db stats``: scenes, candidates, label events, agreement, progress, models, picks."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from store.db import picks_sql
from store.db.core import StoreCore
from store.db.records import DISPUTED


@dataclass(frozen=True)
class SceneCounts:
    """One scene's counts by the definitions of ``binpick db stats`` (:mod:`annotator.progress`).

    scene_id, path (as recorded), capture; candidates: its candidates (every sampling); labelled:
    candidates with a current feasible / infeasible label (disputed included); done: candidates with
    any current label (skips included); labels, skips: operator -> candidates on which their current
    label is feasible / infeasible, or skip.
    """

    scene_id: str
    path: Path
    capture: str | None
    candidates: int
    labelled: int = 0
    done: int = 0
    labels: dict[str, int] = field(default_factory=dict)
    skips: dict[str, int] = field(default_factory=dict)


class StatsMixin(StoreCore):
    """:class:`store.db.LabelStore`'s statistics."""

    def scene_counts(self) -> list[SceneCounts]:
        """Every scene's :class:`SceneCounts`, in the order the scenes were added: what the app shows
        for a scene it has not opened (read from the views ``db stats`` reads, three queries)."""
        with self._lock:
            scenes = self._conn.execute(
                "SELECT s.scene_id, s.path, s.capture, count(c.id) FROM scenes s"
                " LEFT JOIN candidates c ON c.scene_id = s.scene_id GROUP BY s.scene_id ORDER BY s.added_at, s.scene_id"
            ).fetchall()
            overall = self._conn.execute(
                "SELECT c.scene_id, sum(l.label != 'skip'), count(*) FROM candidate_labels l"
                " JOIN candidates c ON c.id = l.candidate_id GROUP BY c.scene_id"
            ).fetchall()
            mine = self._conn.execute(
                "SELECT c.scene_id, o.operator, sum(o.label != 'skip'), sum(o.label = 'skip') FROM operator_labels o"
                " JOIN candidates c ON c.id = o.candidate_id GROUP BY c.scene_id, o.operator"
            ).fetchall()
        labelled = {scene: (int(n), int(done)) for scene, n, done in overall}
        labels: dict[str, dict[str, int]] = {}
        skips: dict[str, dict[str, int]] = {}
        for scene, operator, n, skipped in mine:
            if n:
                labels.setdefault(scene, {})[operator] = int(n)
            if skipped:
                skips.setdefault(scene, {})[operator] = int(skipped)
        return [
            SceneCounts(
                scene_id,
                Path(path),
                capture,
                int(n),
                *labelled.get(scene_id, (0, 0)),
                labels.get(scene_id, {}),
                skips.get(scene_id, {}),
            )
            for scene_id, path, capture, n in scenes
        ]

    def stats(self, target: int = 24000) -> dict[str, Any]:
        """Counts for ``binpick db stats``.

        Keys: ``scenes``, ``candidates``, ``label_events`` (``total``, ``undo``, ``by_source``,
        ``by_operator``), ``labelled_candidates`` (candidates with at least one current
        feasible/infeasible label), ``labels`` (overall label -> candidates), ``disagreements``,
        ``agreement`` (``candidates`` with opinions of two or more operators, how many of them
        ``agreeing``, ``fraction``), ``robot_agreement`` (operators against the robot's pick
        outcomes on the same candidates: :func:`store.db.picks_sql.robot_agreement`), ``labelled_by_operator`` (current feasible/infeasible labels),
        ``skipped_by_operator`` (current skips): the definitions of :mod:`annotator.progress` (README, *Counts*),
        ``progress`` (``target``, ``labelled``, ``fraction``), ``predictions`` (model version ->
        count), ``models``, ``picks`` (``total``, ``success``), ``exports``, ``schema_version``,
        ``labels_not_sampled``: labelled candidates (a current feasible / infeasible label) that the
        latest sampling of their scene did not find again (their sampler parameters are not the
        scene's newest; made before a sampler or guard change: still labels, still shown).
        """
        with self._lock:
            one = lambda sql: self._conn.execute(sql).fetchone()[0]  # noqa: E731
            by = lambda sql: dict(self._conn.execute(sql).fetchall())  # noqa: E731
            rows = self._conn.execute(
                "SELECT label, n_feasible + n_infeasible >= 2, count(*) FROM candidate_labels GROUP BY 1, 2"
            ).fetchall()
            overall: dict[str, int] = {}
            for lab, _, n in rows:
                overall[lab] = overall.get(lab, 0) + n
            labelled = sum(n for lab, n in overall.items() if lab != "skip")
            several = sum(n for _, multiple, n in rows if multiple)
            agreeing = several - overall.get(DISPUTED, 0)
            result = {
                "scenes": one("SELECT count(*) FROM scenes"),
                "candidates": one("SELECT count(*) FROM candidates"),
                "label_events": {
                    "total": one("SELECT count(*) FROM label_events"),
                    "undo": one("SELECT count(*) FROM label_events WHERE undoes_event_id IS NOT NULL"),
                    "by_source": by("SELECT source, count(*) FROM label_events GROUP BY source ORDER BY source"),
                    "by_operator": by(
                        "SELECT operator, count(*) FROM label_events GROUP BY operator ORDER BY operator"
                    ),
                },
                "labelled_candidates": labelled,
                "labels": {lab: overall.get(lab, 0) for lab in ("feasible", "infeasible", DISPUTED, "skip")},
                "disagreements": overall.get(DISPUTED, 0),
                "agreement": {
                    "candidates": several,
                    "agreeing": agreeing,
                    "fraction": round(agreeing / several, 4) if several else None,
                },
                "labelled_by_operator": by(
                    "SELECT operator, count(*) FROM operator_labels WHERE label != 'skip' GROUP BY operator"
                    " ORDER BY operator"
                ),
                "skipped_by_operator": by(
                    "SELECT operator, count(*) FROM operator_labels WHERE label = 'skip' GROUP BY operator"
                    " ORDER BY operator"
                ),
                "progress": {
                    "target": int(target),
                    "labelled": labelled,
                    "fraction": round(labelled / target, 4) if target > 0 else None,
                },
                "predictions": by(
                    "SELECT model_version, count(*) FROM predictions GROUP BY model_version ORDER BY model_version"
                ),
                "models": one("SELECT count(*) FROM models"),
                "picks": {
                    "total": one("SELECT count(*) FROM picks"),
                    "success": one("SELECT coalesce(sum(success), 0) FROM picks"),
                },
                "robot_agreement": picks_sql.robot_agreement(self._conn),
                "exports": one("SELECT count(*) FROM exports"),
                "labels_not_sampled": one(
                    "SELECT count(*) FROM candidate_labels l JOIN candidates c ON c.id = l.candidate_id"
                    " WHERE l.label != 'skip' AND c.sampler_id <"
                    " (SELECT max(c2.sampler_id) FROM candidates c2 WHERE c2.scene_id = c.scene_id)"
                ),
                "schema_version": one("PRAGMA user_version"),
            }
        return result
