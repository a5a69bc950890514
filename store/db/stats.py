"""The counts of ``binpick db stats``: scenes, candidates, label events, agreement, progress, models, picks."""

from __future__ import annotations

from typing import Any

from store.db import picks_sql
from store.db.core import StoreCore
from store.db.records import DISPUTED


class StatsMixin(StoreCore):
    """:class:`store.db.LabelStore`'s statistics."""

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
