"""The failure report as the app shows it (no UI code): the model and its parent judged on the same
labelled candidates, the plotly figures of :mod:`annotator.report_html`, and the worst cases and
likely label errors as lists of candidates the operator can open in 3D or review in the queue."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from annotator.failure_modes import FailureReport, failure_report, likely_label_errors
from annotator.labelled_data import LabelRule
from annotator.report_html import CASES, figures, parent_checkpoint, worst_cases
from model.gripper import Gripper
from store.candidates import id_to_hex
from store.db import LabelStore

#: the lists of cases, in the order the Report tab shows them
CASE_LISTS = {
    "false_positives": "Worst false positives (highest scores labelled infeasible)",
    "false_negatives": "Worst false negatives (lowest scores labelled feasible)",
    "label_errors": "Likely label errors (confident learning, most confident first)",
}


@dataclass(frozen=True)
class Case:
    """One listed candidate: id (16 hex digits, as the app shows it), score, label, scene, operators."""

    candidate: str
    score: float
    label: str
    scene: str
    operators: str

    def line(self) -> str:
        return f"{self.candidate} · score {self.score:.2f} · {self.label} · {self.operators}"


@dataclass(frozen=True)
class AppReport:
    """reports: ``model`` (and ``parent``) on the same candidates; figures: plotly figures by name
    (pr, roc, reliability, confusion, strata); cases: the lists of :data:`CASE_LISTS`;
    label_errors: ids of every likely label error (the queue filter)."""

    reports: dict[str, FailureReport]
    figures: dict[str, Any]
    cases: dict[str, list[Case]]
    label_errors: frozenset[int]

    def summary(self) -> dict[str, Any]:
        """Per model: version, scope, candidates, AP, ROC-AUC, accuracy, ECE (from ``to_dict``)."""
        out = {}
        for name, report in self.reports.items():
            d = report.to_dict()
            metrics = d.get("metrics", {})
            out[name] = {
                "version": report.model["version"],
                "candidates": len(report.labels),
                **{
                    k: metrics.get(k)
                    for k in ("average_precision", "roc_auc", "accuracy", "expected_calibration_error")
                },
            }
        return out


def _cases(report: FailureReport, rows: np.ndarray) -> list[Case]:
    labels = report.labels
    return [
        Case(
            candidate=str(id_to_hex(int(labels.ids[r]))),
            score=float(report.score[r]),
            label="feasible" if labels.label[r] else "infeasible",
            scene=str(labels.scene_id[r]),
            operators=str(labels.operators[r]),
        )
        for r in rows.tolist()  # a loop over at most CASES rows
    ]


def build_app_report(
    store: LabelStore,
    model_dir: Path | str,
    rule: LabelRule | None = None,
    gripper: Gripper | None = None,
    count: int = CASES,
    log: Callable[[str], None] | None = None,
) -> AppReport:
    """The report of the checkpoint ``model_dir`` (held out: the validation scenes its retrain kept,
    every label for a model trained elsewhere), with its parent when that checkpoint is on disk.

    Raises :class:`annotator.failure_modes.ReportError` when there is nothing to judge it on.
    """
    report = failure_report(store, model_dir, rule=rule, gripper=gripper, log=log)
    reports = {"model": report}
    parent = parent_checkpoint(Path(model_dir))
    if parent is not None:
        reports["parent"] = failure_report(
            store, parent, rule=rule, gripper=gripper, scenes=report.labels.scenes(), log=log
        )
    rows = worst_cases(report, count)
    flagged = likely_label_errors(report.score, report.labels.label)[0]
    return AppReport(
        reports=reports,
        figures=figures(reports),
        cases={name: _cases(report, rows[name]) for name in CASE_LISTS},
        label_errors=frozenset(int(i) for i in report.labels.ids[flagged].tolist()),
    )
