"""``binpick report --db FILE --model CKPT [--json] [--all | --folds K] [--threshold P]``

Failure modes of a model on the labelled candidates it did not train on (:mod:`annotator.failure_modes`):
the confusion matrix, false positives and false negatives grouped by physics-tied causes (missing
depth in the jaw region, near the bin / ROI border, touching neighbours, tilted surface, opening
width near the gripper's limits) with counts, rates and candidate ids, and likely label errors
(confident learning). ``--folds K`` judges every label by cross-validation over scenes instead (K
fine-tunes of the model, each scoring the scenes it did not see). ``--json`` prints the whole
report as one object.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import tyro

from cli.label_flags import LabelRuleFlags
from store.outputs import Output, check_outputs


@dataclass
class ReportArgs:
    """Failure modes of a model on the labelled candidates."""

    db: Path
    """The label database."""
    model: Path
    """Checkpoint folder of the model to judge."""
    json: bool = False
    """Print the whole report as one JSON object."""
    all: bool = False
    """Judge every labelled candidate, also those of the model's training scenes."""
    threshold: float = 0.5
    """Score at and above which a grasp counts as predicted feasible."""
    gripper: Path | None = None
    """Gripper file for the geometric causes (default: the model's)."""
    folds: int = 0
    """Cross-validate by scene instead: K fine-tunes of the model score every label out of fold (K >= 2)."""
    fold_epochs: int = 3
    """--folds: epochs of each fine-tune."""
    threads: int | None = None
    """--folds: torch CPU threads."""
    show: int = 5
    """Text output: candidate ids listed per group."""
    min_clearance_mm: float = 4.0
    """Touching neighbours below this clearance around the open fingers."""
    border_mm: float = 10.0
    """Near the border within this distance of the ROI / image border."""
    tilt_deg: float = 30.0
    """Tilted above this angle between surface normal and viewing ray."""
    missing_depth: float = 0.10
    """Missing depth above this share of the jaw region."""
    width_margin_mm: float = 4.0
    """Width near the gripper's limits within this margin."""
    insertion_mm: float = 5.0
    """How far past the contacts the finger pads must reach (surfaces above that level obstruct)."""
    html: Path | None = None
    """Also write the report as one self-contained HTML file (plots, crops of the worst cases; opens offline);
    an HTML file already there is replaced."""
    labels: Annotated[LabelRuleFlags, tyro.conf.arg(name="")] = field(default_factory=LabelRuleFlags)


def run(args: ReportArgs) -> dict[str, Any]:
    from annotator.failure_modes import CauseThresholds, failure_report
    from annotator.retrain import stderr_log
    from model.gripper import Gripper
    from store.db import LabelStore

    thresholds = CauseThresholds(
        missing_depth_fraction=args.missing_depth,
        border_distance_m=args.border_mm / 1000,
        clearance_m=args.min_clearance_mm / 1000,
        tilt_deg=args.tilt_deg,
        width_margin_m=args.width_margin_mm / 1000,
        insertion_m=args.insertion_mm / 1000,
    )
    check_outputs(  # the one output rule (store.outputs), before anything is read
        [None if args.html is None else Output("--html", args.html, "html")],
        inputs=[args.model, args.gripper],
        databases=[args.db],
    )
    gripper = Gripper.load(args.gripper) if args.gripper else None
    rule = args.labels.rule()
    with LabelStore.open(args.db, create=False) as store:
        report = failure_report(
            store,
            args.model,
            scope="all" if args.all else "held_out",
            threshold=args.threshold,
            rule=rule,
            thresholds=thresholds,
            gripper=gripper,
            folds=args.folds,
            fold_epochs=args.fold_epochs,
            threads=args.threads,
            log=None if args.json else stderr_log,
        )
        out = report.to_dict()
        if args.html is not None:
            out["html"] = str(write_report_html(args, store, report, rule, thresholds, gripper))
        return out


def write_report_html(args: ReportArgs, store, report, rule, thresholds, gripper) -> Path:
    """The HTML page of ``report`` (and of the model's parent on the same candidates, if any)."""
    from annotator.failure_modes import failure_report
    from annotator.report_html import parent_checkpoint, write_html
    from model.inference import load_model

    assert args.html is not None
    reports = {"model": report}
    parent = parent_checkpoint(args.model) if not args.folds else None
    if parent is not None:
        reports["parent"] = failure_report(
            store, parent, threshold=args.threshold, rule=rule, thresholds=thresholds, gripper=gripper,
            scenes=report.labels.scenes(),
        )  # fmt: skip
    return write_html(args.html, store, reports, load_model(args.model).crop)


def _ids(ids: list[str], show: int) -> str:
    if not ids:
        return ""
    more = f" (+{len(ids) - show})" if len(ids) > show else ""
    return "  " + " ".join(ids[:show]) + more


def _pct(value: float | None) -> str:
    return "  n/a" if value is None else f"{100 * value:4.0f}%"


def text(report: dict[str, Any], show: int = 5) -> str:
    c, m, n = report["confusion"], report["metrics"], report["counts"]
    fmt = lambda k: "n/a" if m.get(k) is None else f"{m[k]:.3f}"  # noqa: E731
    lines = [
        f"model {report['model']['version']} on {report['database']}",
        f"scope: {report['scope']}: {n['candidates']} candidates ({n['feasible']} feasible) in {n['scenes']} scenes",
        f"AP {fmt('average_precision')}  ROC-AUC {fmt('roc_auc')}  accuracy@{report['threshold']} "
        f"{fmt('accuracy')}  ECE {fmt('expected_calibration_error')}",
        "",
        f"                 labelled feasible  labelled infeasible   (threshold {report['threshold']})",
        f"  predicted yes  {c['true_positive']:>17}  {c['false_positive']:>19}",
        f"  predicted no   {c['false_negative']:>17}  {c['true_negative']:>19}",
        "",
        "cause                 grasps  error rate (without)   FP  FN",
    ]
    for name, g in report["causes"].items():
        lines.append(
            f"  {name:<20} {g['candidates']:>6}  {_pct(g['error_rate'])} ({_pct(g['error_rate_without'])})"
            f"   {g['false_positives']['count']:>3} {g['false_negatives']['count']:>3}   {g['description']}"
        )
        fp, fn = g["false_positives"]["ids"], g["false_negatives"]["ids"]
        if fp:
            lines.append("      FP" + _ids(fp, show))
        if fn:
            lines.append("      FN" + _ids(fn, show))
    le = report["label_errors"]
    lines += ["", f"likely label errors (confident learning): {le['count']}"]
    if le["count"]:
        lines.append(
            "  share by cause: "
            + ", ".join(f"{k} {_pct(g['share']).strip()} ({_pct(g['share_without']).strip()} without)"
                        for k, g in le["by_cause"].items())
        )  # fmt: skip
    for row in le["candidates"][:show]:
        lines.append(f"  {row['id']}  labelled {row['label']:<10} score {row['score']:.3f}  by {row['operators']}")
    if report["skipped_scenes"]:
        lines.append(f"scenes not found on disk (skipped): {', '.join(report['skipped_scenes'])}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    args = tyro.cli(ReportArgs, args=argv, prog="binpick report")
    report = run(args)
    print(json.dumps(report, indent=2) if args.json else text(report, args.show))
    if "html" in report and not args.json:
        print(f"html: {report['html']}")
    return 0
