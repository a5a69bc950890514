"""The failure report as one self-contained HTML file (``binpick report --html OUT.html``).

Figures (plotly; its JavaScript is embedded once in the page, nothing is fetched, so the file
opens offline): precision-recall and ROC curves, a reliability diagram with the expected
calibration error, the confusion matrix at the threshold, and the failure strata (the report's
causes) as a bar chart ranked by error rate. When the model has a parent (the checkpoint its
retrain fine-tuned) and that checkpoint is still on disk, the parent is judged on the same
labelled candidates and shown beside the model in every figure. Below the figures, the worst
false positives (highest scores labelled infeasible), the worst false negatives (lowest scores
labelled feasible) and the likely label errors are listed with the crop the CNN saw as a PNG
thumbnail (data URI).
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from annotator.failure_modes import CAUSES, FailureReport, likely_label_errors
from annotator.labelled_data import labelled_crops
from model.crops import CropConfig, display_height
from model.metrics import expected_calibration_error
from store.candidates import id_to_hex
from store.db import LabelStore
from store.errors import BinpickError
from store.write import atomic_file

#: rows of each list of cases (worst false positives, worst false negatives, likely label errors)
CASES = 12
THUMB_PX = 96
RELIABILITY_BINS = 10


@dataclass(frozen=True)
class Curves:
    """Precision-recall, ROC and reliability of (N,) scores against (N,) 0/1 labels."""

    recall: np.ndarray
    precision: np.ndarray
    fpr: np.ndarray
    tpr: np.ndarray
    bin_confidence: np.ndarray  # (B,) mean score per used bin
    bin_accuracy: np.ndarray  # (B,) fraction feasible per used bin
    bin_count: np.ndarray  # (B,) candidates per used bin
    ece: float

    @classmethod
    def of(cls, scores: np.ndarray, labels: np.ndarray, bins: int = RELIABILITY_BINS) -> Curves:
        p = np.asarray(scores, np.float64)
        y = np.asarray(labels).astype(bool)
        order = np.argsort(-p, kind="stable")
        s, t = p[order], y[order]
        last = np.r_[s[1:] != s[:-1], True] if len(s) else np.zeros(0, bool)  # one point per threshold
        tp, fp = np.cumsum(t)[last], np.cumsum(~t)[last]
        n_pos, n_neg = max(int(y.sum()), 1), max(int((~y).sum()), 1)
        recall, precision = np.r_[0.0, tp / n_pos], np.r_[1.0, tp / np.maximum(tp + fp, 1)]
        fpr, tpr = np.r_[0.0, fp / n_neg], np.r_[0.0, tp / n_pos]
        index = np.clip((p * bins).astype(np.int64), 0, bins - 1)
        count = np.bincount(index, minlength=bins)
        used = count > 0
        mean_p = np.bincount(index, weights=p, minlength=bins)[used] / count[used]
        mean_y = np.bincount(index, weights=y.astype(np.float64), minlength=bins)[used] / count[used]
        ece = expected_calibration_error(p, y.astype(np.int64), bins) if len(p) else float("nan")
        return cls(recall, precision, fpr, tpr, mean_p, mean_y, count[used], float(ece))


def thumbnail(crop: np.ndarray, size: int = THUMB_PX) -> str:
    """A crop (C, S, S) or (S, S) in [-1, 1] (model.crops) as a PNG data URI: height above the
    grasp centre in grey (holes black, from the validity channel when there is one), the closing
    axis in orange through the centre."""
    array = np.asarray(crop, np.float32)
    image = display_height(array.reshape(1, -1, array.shape[-2], array.shape[-1]))[0]
    grey = np.clip((image + 1.0) * 127.5, 0, 255).astype(np.uint8)
    big = cv2.resize(grey, (size, size), interpolation=cv2.INTER_NEAREST)
    rgb = cv2.cvtColor(big, cv2.COLOR_GRAY2BGR)
    c = size // 2
    cv2.line(rgb, (size // 5, c), (size - size // 5, c), (0, 140, 255), 1)
    cv2.circle(rgb, (c, c), 2, (0, 140, 255), -1)
    ok, png = cv2.imencode(".png", rgb)
    assert ok
    return "data:image/png;base64," + base64.b64encode(png.tobytes()).decode("ascii")


def worst_cases(report: FailureReport, count: int = CASES) -> dict[str, np.ndarray]:
    """Row indices into the report's candidates: worst false positives (highest score first),
    worst false negatives (lowest score first) and likely label errors (most confident first)."""
    fp = np.flatnonzero(report.false_positive)
    fn = np.flatnonzero(report.false_negative)
    errors = likely_label_errors(report.score, report.labels.label)[0]
    return {
        "false_positives": fp[np.argsort(-report.score[fp], kind="stable")][:count],
        "false_negatives": fn[np.argsort(report.score[fn], kind="stable")][:count],
        "label_errors": errors[:count],
    }


def case_thumbnails(store: LabelStore, report: FailureReport, rows: np.ndarray, crop: CropConfig) -> list[str]:
    """Data URIs of the crops of the report's candidates ``rows`` (in that order)."""
    if len(rows) == 0:
        return []
    unique = np.unique(rows)
    cut = labelled_crops(store, report.labels.subset(unique), crop)
    by_id = {int(i): k for k, i in enumerate(cut.labels.ids.tolist())}
    return [thumbnail(cut.crops[by_id[int(report.labels.ids[r])]]) for r in rows.tolist()]


def parent_checkpoint(model_dir: Path) -> Path | None:
    """The checkpoint folder the model's retrain fine-tuned (from its ``model.json``), when it is still there."""
    from store.jsonio import read_json

    try:
        meta = read_json(Path(model_dir) / "model.json", "a checkpoint's configuration")
    except BinpickError:
        return None
    retrain = meta.get("training", {}).get("retrain") if isinstance(meta, dict) else None
    parent = retrain.get("parent") if isinstance(retrain, dict) else None
    if not isinstance(parent, str) or not (Path(parent) / "model.json").is_file():
        return None
    return Path(parent)


# --- figures ------------------------------------------------------------------------------------

COLOURS = {"model": "#1f77b4", "parent": "#ff7f0e"}


def _named(reports: dict[str, FailureReport]) -> dict[str, str]:
    return {k: f"{k} {r.model['version']}" for k, r in reports.items()}


def figures(reports: dict[str, FailureReport]) -> dict[str, Any]:
    """The plotly figures, keyed by the div id they get: ``reports`` maps ``model`` (and
    ``parent``) to its report on the same candidates."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    names = _named(reports)
    curves = {k: Curves.of(r.score, r.labels.label) for k, r in reports.items()}
    pr, roc, rel = go.Figure(), go.Figure(), go.Figure()
    for k, c in curves.items():
        line = {"color": COLOURS[k]}
        pr.add_scatter(x=c.recall, y=c.precision, mode="lines", name=names[k], line_shape="hv", line=line)
        roc.add_scatter(x=c.fpr, y=c.tpr, mode="lines", name=names[k], line=line)
        rel.add_scatter(
            x=c.bin_confidence, y=c.bin_accuracy, mode="lines+markers", name=f"{names[k]} (ECE {c.ece:.3f})",
            line=line, text=[f"{n} candidates" for n in c.bin_count.tolist()],
        )  # fmt: skip
    roc.add_scatter(x=[0, 1], y=[0, 1], mode="lines", name="chance", line={"dash": "dot", "color": "grey"})
    rel.add_scatter(x=[0, 1], y=[0, 1], mode="lines", name="calibrated", line={"dash": "dot", "color": "grey"})
    pr.update_layout(title="Precision-recall", xaxis_title="recall", yaxis_title="precision")
    roc.update_layout(title="ROC", xaxis_title="false positive rate", yaxis_title="true positive rate")
    rel.update_layout(
        title="Reliability (ECE " + ", ".join(f"{k} {c.ece:.3f}" for k, c in curves.items()) + ")",
        xaxis_title="mean score in bin", yaxis_title="fraction labelled feasible",
    )  # fmt: skip
    for fig in (pr, roc, rel):
        fig.update_xaxes(range=[0, 1])
        fig.update_yaxes(range=[0, 1.02])

    confusion = make_subplots(rows=1, cols=len(reports), subplot_titles=list(names.values()))
    for col, r in enumerate(reports.values(), start=1):
        c = r.confusion()
        z = [[c["true_positive"], c["false_positive"]], [c["false_negative"], c["true_negative"]]]
        confusion.add_heatmap(
            z=z, x=["labelled feasible", "labelled infeasible"], y=["predicted feasible", "predicted infeasible"],
            text=z, texttemplate="%{text}", colorscale="Blues", showscale=False, row=1, col=col,
        )  # fmt: skip
    first = next(iter(reports.values()))
    confusion.update_layout(title=f"Confusion matrix at threshold {first.threshold}")
    confusion.update_yaxes(autorange="reversed")
    for col in range(2, len(reports) + 1):
        confusion.update_yaxes(showticklabels=False, row=1, col=col)

    causes = {k: r.causes() for k, r in reports.items()}
    model_causes = causes["model"]
    ranked = sorted(model_causes, key=lambda name: -(model_causes[name]["error_rate"] or 0.0))
    strata = go.Figure()
    for k, groups in causes.items():
        strata.add_bar(
            x=ranked, y=[groups[n]["error_rate"] or 0.0 for n in ranked], name=names[k], marker_color=COLOURS[k],
            hovertext=[f"{groups[n]['candidates']} grasps" for n in ranked],
        )  # fmt: skip
    strata.update_layout(
        title="Failure strata: error rate of the grasps with each cause (ranked)", barmode="group",
        yaxis_title="error rate (FP + FN) / grasps with the cause",
    )  # fmt: skip
    return {"pr": pr, "roc": roc, "reliability": rel, "confusion": confusion, "strata": strata}


# --- the page -----------------------------------------------------------------------------------

STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
.figures { display: grid; grid-template-columns: repeat(auto-fill, minmax(560px, 1fr)); gap: 1em; }
.figure { min-height: 420px; border: 1px solid #ddd; }
.cases { display: flex; flex-wrap: wrap; gap: 0.6em; }
figure.case { margin: 0; width: 10em; font-size: 0.8em; }
figure.case img { width: 96px; height: 96px; image-rendering: pixelated; display: block; }
table { border-collapse: collapse; } td, th { padding: 0.2em 0.8em; border-bottom: 1px solid #eee; text-align: left; }
code { font-size: 0.95em; }
"""


def _metric_table(reports: dict[str, FailureReport]) -> str:
    dicts = {k: r.to_dict() for k, r in reports.items()}
    keys = ["average_precision", "roc_auc", "accuracy", "expected_calibration_error"]
    head = "".join(f"<th>{html.escape(n)}</th>" for n in _named(reports).values())

    def cell(value: Any) -> str:
        return "n/a" if value is None else f"{value:.3f}"

    body = "".join(
        f"<tr><td>{k}</td>" + "".join(f"<td>{cell(d['metrics'].get(k))}</td>" for d in dicts.values()) + "</tr>"
        for k in keys
    )
    return f"<table><tr><th>metric</th>{head}</tr>{body}</table>"


def scene_names(store: LabelStore) -> dict[str, str]:
    """scene_id -> the scene's file name as the app lists it (``name:capture`` for one capture of
    a multi-capture file)."""
    return {s.scene_id: s.path.name + (f":{s.capture}" if s.capture else "") for s in store.scenes()}


#: how to open a listed case in the app (viser gives the server no page address, so no link can
#: carry the candidate: the operator pastes the id into the Label tab's Go to field)
GO_TO_NOTE = (
    "To open a case in the app, run <code>binpick serve</code> on this database and paste the case's "
    "<em>Go to</em> text (its candidate id) into the Label tab's <em>Go to</em> field: its scene opens "
    "and the candidate is selected."
)


def _cases_html(
    title: str, report: FailureReport, rows: np.ndarray, thumbs: list[str], kind: str, names: dict[str, str]
) -> str:
    items = []
    labels = report.labels
    for r, uri in zip(rows.tolist(), thumbs, strict=True):
        cid = id_to_hex(int(labels.ids[r]))
        label = "feasible" if labels.label[r] == 1 else "infeasible"
        items.append(
            f'<figure class="case {kind}" data-candidate="{cid}"><img alt="crop of {cid}" src="{uri}">'
            f"<figcaption>score {report.score[r]:.3f}, labelled {label}<br>"
            f"scene {html.escape(names.get(str(labels.scene_id[r]), str(labels.scene_id[r])[:8]))}, "
            f"by {html.escape(str(labels.operators[r]))}<br>"
            f'Go to: <code class="go-to" title="paste into Go to in the app">{cid}</code>'
            "</figcaption></figure>"
        )
    empty = "" if items else "<p>none</p>"
    return f'<h2>{html.escape(title)} ({len(rows)})</h2><div class="cases" id="{kind}">{"".join(items)}{empty}</div>'


def render_html(store: LabelStore, reports: dict[str, FailureReport], crop: CropConfig) -> str:
    """The whole page for ``reports`` (``model`` and optionally ``parent``); crops cut with ``crop``."""
    import plotly.offline

    model = reports["model"]
    divs = []
    for key, fig in figures(reports).items():
        fig.update_layout(template="plotly_white", margin={"l": 60, "r": 20, "t": 60, "b": 50})
        body = fig.to_html(full_html=False, include_plotlyjs=False, div_id=f"fig-{key}", config={"displaylogo": False})
        divs.append(f'<div class="figure">{body}</div>')
    cases = worst_cases(model)
    sections = []
    titles = {
        "false_positives": "Worst false positives (highest scores labelled infeasible)",
        "false_negatives": "Worst false negatives (lowest scores labelled feasible)",
        "label_errors": "Likely label errors (confident learning, most confident first)",
    }
    names = scene_names(store)
    for kind, rows in cases.items():
        thumbs = case_thumbnails(store, model, rows, crop)
        sections.append(_cases_html(titles[kind], model, rows, thumbs, kind, names))
    le = model.label_errors()
    strata = ", ".join(
        f"{k} {100 * (g['share'] or 0):.0f} % ({100 * (g['share_without'] or 0):.0f} % without)"
        for k, g in le["by_cause"].items()
    )
    counts = model.to_dict()["counts"]
    parent_note = (
        f"<p>Parent: <code>{html.escape(reports['parent'].model['version'])}</code>, judged on the same candidates.</p>"
        if "parent" in reports
        else "<p>No parent checkpoint to compare with.</p>"
    )
    title = f"binpick report: {model.model['version']}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<script type="text/javascript">{plotly.offline.get_plotlyjs()}</script>
<style>{STYLE}</style></head>
<body>
<h1>{html.escape(title)}</h1>
<p>Database <code>{html.escape(model.database)}</code>; scope: {html.escape(model.scope)};
{counts["candidates"]} labelled candidates ({counts["feasible"]} feasible) in {counts["scenes"]} scene(s);
threshold {model.threshold}.</p>
{parent_note}
{_metric_table(reports)}
<div class="figures">{"".join(divs)}</div>
<p>Likely label errors: {le["count"]}; share by cause: {html.escape(strata) or "-"}.
Causes: {html.escape(", ".join(CAUSES))} (see <code>binpick report --help</code>).</p>
<p>{GO_TO_NOTE}</p>
{"".join(sections)}
</body></html>
"""


def write_html(path: Path, store: LabelStore, reports: dict[str, FailureReport], crop: CropConfig) -> Path:
    """Write the page atomically to ``path`` (folders made as needed)."""
    page = render_html(store, reports, crop)
    with atomic_file(Path(path)) as temp:
        temp.write_text(page, encoding="utf-8")
    return Path(path)
