"""The Report tab of one client: the failure report of the model in use, with its parent beside it
(plotly: PR and ROC curves, reliability with ECE, confusion matrix, failure strata), then the
worst false positives / false negatives and the likely label errors as buttons that open the
candidate in 3D, and *Review likely label errors* which makes them the queue (usual keys).

The report is computed in a background thread (:func:`annotator.app_report.build_app_report`):
labelling goes on meanwhile.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from annotator.app_report import CASE_LISTS, AppReport, build_app_report
from store.errors import BinpickError
from viewer.markup import text as md
from viewer.model_control import LABEL_SOURCES

if TYPE_CHECKING:
    from viewer.protocols import LabellingView

FIGURE_ORDER = ("pr", "roc", "reliability", "confusion", "strata")


def summary_markdown(report: AppReport) -> str:
    """Markdown: the versions on one line, then a table of AP, ROC-AUC, accuracy, ECE and the
    candidates judged, one row per metric and one column per model (narrow: fits the panel)."""

    def num(value: Any) -> str:
        return "n/a" if not isinstance(value, int | float) else f"{value:.3f}"

    summary = report.summary()
    versions = " · ".join(f"{name} **{md(s['version'])}**" for name, s in summary.items())
    rows = ["| | " + " | ".join(summary) + " |", "|---|" + "---|" * len(summary)]
    for key, title in PANEL_METRICS.items():
        cells = [str(s[key]) if key == "candidates" else num(s[key]) for s in summary.values()]
        rows.append(f"| {title} | " + " | ".join(cells) + " |")
    return versions + "\n\n" + "\n".join(rows)


#: the summary's rows: key in :meth:`AppReport.summary`, the row's name
PANEL_METRICS = {
    "average_precision": "AP",
    "roc_auc": "ROC-AUC",
    "accuracy": "accuracy",
    "expected_calibration_error": "ECE",
    "candidates": "candidates",
}
#: titles that fit the panel's width (about 360 px), in place of the HTML report's longer ones
PANEL_TITLES = {
    "strata": "Failure strata: error rate by cause",
}


def for_panel(figure: Any, key: str = "") -> Any:
    """A report figure (``key``: its name in :data:`FIGURE_ORDER`) laid out for the narrow panel:
    the legend below the plot, small margins, titles that fit; the confusion matrices' subplot
    titles are the models' roles (their versions are in the summary), below the figure's title."""
    figure.update_layout(
        legend={"orientation": "h", "yanchor": "top", "y": -0.25, "x": 0},
        margin={"l": 45, "r": 10, "t": 60, "b": 10},
        title={"font": {"size": 14}, "x": 0.02, "xanchor": "left", "y": 1.0, "yanchor": "top", "pad": {"t": 10}},
    )
    if key in PANEL_TITLES:
        figure.update_layout(title_text=PANEL_TITLES[key])
    if key == "strata":
        figure.update_layout(yaxis_title="error rate")
        figure.update_xaxes(tickfont_size=10)
    if key == "confusion":
        figure.update_layout(margin_t=80)
        figure.update_traces(x=["feasible", "infeasible"], y=["feasible", "infeasible"])
        figure.update_xaxes(title_text="labelled")
        figure.update_yaxes(title_text="predicted", row=1, col=1)
        for annotation in figure.layout.annotations:
            annotation.update(text=str(annotation.text).split(" ", 1)[0], font_size=12, yshift=4)
    return figure


class ReportTab:
    """The controls of the Report tab for ``view``; built inside the tab (``tab``: its handle)."""

    def __init__(self, view: LabellingView, tab: Any) -> None:
        self.view = view
        self.tab = tab
        gui = view.client.gui
        self.labels = gui.add_dropdown(
            "Labels from", tuple(LABEL_SOURCES), initial_value=view.app.models.default_labels()
        )
        self.build_button = gui.add_button("Build report")
        self.build_button.on_click(lambda _e: self.build())
        self.status = gui.add_markdown("*The model in use judged on labels it did not train on, beside its parent.*")
        self.review_button = gui.add_button("Review likely label errors in the queue", visible=False)
        self.review_button.on_click(lambda _e: self.review())
        self.clear_button = gui.add_button("Queue every candidate again", visible=False)
        self.clear_button.on_click(lambda _e: self.clear_review())
        self.report: AppReport | None = None
        self.plots: dict[str, Any] = {}
        self.case_buttons: dict[str, list[Any]] = {}
        self._folder: Any = None
        self._building = threading.Lock()

    def build(self) -> threading.Thread | None:
        """Compute the report in a background thread (returned; None when one is being built)."""
        if not self._building.acquire(blocking=False):
            return None
        self.build_button.disabled = True
        self.status.content = "*building the report…*"
        thread = threading.Thread(target=self._build, name="report", daemon=True)
        thread.start()
        return thread

    def _build(self) -> None:
        try:
            folder = self.view.app.models.folder
            if folder is None:
                raise BinpickError("no model in use (the app shows the sampler's quality): nothing to report on")
            rule = self._rule()
            report = build_app_report(self.view.app.book.store, folder, rule, self.view.app.catalog.gripper)
            self.show(report)
        except BinpickError as error:
            self.status.content = f"**Cannot build the report:** {md(error)}"
        finally:
            self.build_button.disabled = False
            self._building.release()

    def _rule(self) -> Any:
        from annotator.labelled_data import LabelRule

        return LabelRule(sources=LABEL_SOURCES[str(self.labels.value)])

    def show(self, report: AppReport) -> None:
        """Replace what the tab shows with ``report``: figures, then the lists of cases."""
        gui = self.view.client.gui
        self.report = report
        if self._folder is not None:
            self._folder.remove()
        with self.tab:
            self._folder = gui.add_folder("Report", expand_by_default=True)
        with self._folder:
            gui.add_markdown(summary_markdown(report))
            self.plots = {k: gui.add_plotly(for_panel(report.figures[k], k), aspect=1.2) for k in FIGURE_ORDER}
            self.case_buttons = {}
            for name, title in CASE_LISTS.items():
                with gui.add_folder(title, expand_by_default=name == "label_errors"):
                    cases = report.cases[name]
                    if not cases:
                        gui.add_markdown("*none*")
                    self.case_buttons[name] = [self._case_button(case.line(), case.candidate) for case in cases]
        n = len(report.label_errors)
        self.status.content = f"Report of {md(report.reports['model'].model['version'])}: {n} likely label error(s)."
        self.review_button.visible = n > 0

    def _case_button(self, label: str, candidate: str) -> Any:
        button = self.view.client.gui.add_button(label)
        button.on_click(lambda _e: self.open_case(candidate))
        return button

    def open_case(self, candidate: str) -> int | None:
        """Select the listed candidate (its scene opened when needed): the 3D view turns to it."""
        return self.view.go_to(candidate)

    def review(self) -> None:
        """Make the likely label errors the queue (label filter "labelled"), reviewed with the usual keys."""
        if self.report is not None and self.report.label_errors:
            self.view.review(self.report.label_errors)
            self.clear_button.visible = True

    def clear_review(self) -> None:
        self.view.review(None)
        self.clear_button.visible = False
