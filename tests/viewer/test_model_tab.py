"""The Model and Report tabs, server side: a retrain started from the app's method runs in the
background (progress, metrics, a new version with its parent), cancel leaves nothing, labelling
goes on meanwhile, switching follows the new model; the report lists open candidates in 3D."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import viser

from annotator.catalog import SceneEntry
from annotator.cnn_scorer import CnnScorer
from annotator.factory import make_catalog
from annotator.grasps import SceneGrasps
from annotator.labels import LabelBook
from bench.fake_browser import FakeBrowser, wait_for_views
from model.checkpoint import model_version
from store.read import read_scene
from tests.annotator.labelled_db import LabelledDb, add_box_scene, labelled_db, tiny_checkpoint
from tests.annotator.synthetic import GRIPPER, box_candidates
from viewer.app import AppConfig, BinpickApp, ClientView


@dataclass
class ServedDb:
    server: viser.ViserServer
    app: BinpickApp
    db: LabelledDb
    parent: Path
    browser: FakeBrowser
    view: ClientView


def serve_db(folder: Path, scenes: int = 4, label: bool = True) -> ServedDb:
    """The app over ``scenes`` labelled box scenes on disk and one unlabelled (the last), scored
    by a tiny checkpoint."""
    db = labelled_db(folder / "db", scenes=scenes, per_scene=12, label=label)
    path, _ = add_box_scene(db.store, folder / "db", seed=scenes)
    parent = tiny_checkpoint(folder / "parent")
    book = LabelBook(db.store)
    entries = [SceneEntry(p.stem, path=p) for p in [*db.scene_paths, path]]
    scorer = CnnScorer.load(parent, GRIPPER)
    catalog = make_catalog(entries, GRIPPER, book, reader=read_scene, sampler=box_candidates, scorer=scorer)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = BinpickApp(server, catalog, AppConfig(operator="ana"))
    browser = FakeBrowser(server.get_port())
    view = wait_for_views(app, 1)[0]
    return ServedDb(server, app, db, parent, browser, view)


@pytest.fixture
def served_db(tmp_path: Path) -> Iterator[ServedDb]:
    s = serve_db(tmp_path)
    yield s
    s.app.close()
    s.browser.close()
    s.server.stop()
    s.db.store.close()


def wait_until(condition, timeout_s: float = 120.0) -> None:
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


@pytest.mark.slow
def test_a_retrain_from_the_model_tab_makes_a_child_version_and_the_app_can_switch_to_it(served_db):
    s, tab = served_db, served_db.view.gui.model_tab
    events: list[dict] = []
    tab.epochs.value = 2
    assert tab.retrain()
    job = s.app.models.job
    assert job is not None and tab.cancel_button.disabled is False
    job._on_event = lambda e, base=job._on_event: (events.append(e), base(e))  # also record what came
    state = job.wait(180)
    assert state.status == "finished", state.message
    assert [row["epoch"] for row in state.history] == [1, 2]
    assert all("average_precision" in row and "train_loss" in row for row in state.history)
    assert any(e["kind"] == "epoch" for e in events) and tab.progress.value == 100.0
    result = state.result
    assert result is not None and result["parent_version"] == model_version(s.parent)
    record = s.db.store.model(result["version"])
    assert record.parent_version == model_version(s.parent)
    assert "average_precision" in result["metrics"] and result["checkpoint"].startswith(str(s.app.models.models_dir))
    assert tab.switch_button.visible and "finished" in tab.job.content
    tab.switch()
    wait_until(lambda: s.app.scorer.version == result["version"] and not s.app.models.switching)
    assert s.view.grasps is not None and s.view.grasps.model_version == result["version"]
    ids, _, _ = s.db.store.predictions(result["version"])
    assert len(ids) > 0  # the open scene was re-scored and its scores stored under the new version
    assert tab.back_button.visible and not tab.switch_button.visible
    tab.switch_back()
    wait_until(lambda: s.app.scorer.version == model_version(s.parent) and not s.app.models.switching)
    assert s.view.grasps.model_version == model_version(s.parent)


def test_switching_models_rescores_in_place_and_keeps_the_camera_and_the_selection(served_db, tmp_path):
    s, view = served_db, served_db.view
    other = tiny_checkpoint(tmp_path / "other", seed=1)  # other weights: other scores
    assert view.open_scene(len(s.app.catalog) - 1)  # the unlabelled scene: a queue to work through
    before = view.grasps
    assert before is not None and view.session.selected is not None
    parent_scores = before.scores.copy()
    view.set_color_by("score")
    view.select(int(view.session.queue[len(view.session.queue) // 2]))  # by hand: not the queue's head
    selected_id = int(before.candidates.ids[view.session.selected])
    cam = view.client.camera
    cam.position = np.asarray(cam.position) + np.array([0.04, -0.03, 0.25])  # the operator's own view
    cam.look_at = np.asarray(cam.look_at) + np.array([0.01, 0.02, 0.0])
    position, look_at = np.array(cam.position), np.array(cam.look_at)
    colors = np.array(view.candidates.jaws.colors)
    clouds: list[object] = []
    view.scene_view.show = lambda *args, **kwargs: clouds.append(args)  # type: ignore[method-assign]

    def kept_in_place(version: str) -> SceneGrasps:
        """The camera, the selection and the cloud as they were; the scores those of ``version``."""
        after = view.grasps
        assert after is not None and after.model_version == version
        assert after.candidates is before.candidates  # nothing read or sampled again
        assert np.allclose(cam.position, position) and np.allclose(cam.look_at, look_at)
        assert int(after.candidates.ids[view.session.selected]) == selected_id
        assert clouds == []
        index = view.session.selected
        assert f"**{after.scores[index]:.2f}**" in view.gui.candidate.content
        return after

    s.app.models.switch_to(other).join(60)
    assert not s.app.models.switching and s.app.scorer.version == model_version(other)
    switched = kept_in_place(model_version(other))
    expected = CnnScorer.load(other, GRIPPER).score(switched.scene, switched.candidates)
    np.testing.assert_allclose(switched.scores, expected, atol=1e-6)
    assert not np.allclose(switched.scores, parent_scores)
    assert not np.array_equal(view.candidates.jaws.colors, colors)  # the rectangles coloured by the new scores
    ids, scores, _ = s.db.store.predictions(model_version(other))
    stored = dict(zip(ids.tolist(), scores.tolist(), strict=True))
    assert np.allclose([stored[int(i)] for i in switched.candidates.ids], switched.scores, atol=1e-6)

    thread = s.app.models.switch_back()
    assert thread is not None
    thread.join(60)
    back = kept_in_place(model_version(s.parent))
    np.testing.assert_allclose(back.scores, parent_scores, atol=1e-6)
    np.testing.assert_array_equal(view.candidates.jaws.colors, colors)


@pytest.mark.slow
def test_cancel_leaves_no_version_and_no_folder_and_labelling_goes_on_meanwhile(served_db, monkeypatch):
    from annotator import retrain

    def without_early_stop(scratch=False, **overrides):  # a retrain that runs until cancelled
        return retrain.retrain_recipe(scratch, patience=None, **overrides)

    monkeypatch.setattr("viewer.model_control.retrain_recipe", without_early_stop)
    s, tab = served_db, served_db.view.gui.model_tab
    versions = {m.version for m in s.db.store.models()}
    tab.epochs.value = 500
    assert tab.retrain()
    job = s.app.models.job
    assert job is not None
    wait_until(lambda: job.state.epoch >= 1)  # training: the child is busy
    assert s.view.open_scene(len(s.app.catalog) - 1)  # the unlabelled scene
    before = len(s.db.store.events())
    labelled = []
    for _ in range(5):  # labelling while the retrain runs: each label is written at once
        selected = s.view.session.selected
        s.view.label("infeasible")
        labelled.append(selected)
    assert not job.state.done
    assert len(s.db.store.events()) == before + 5
    assert all(s.db.store.current_labels()[int(s.view.grasps.candidates.ids[i])] == "infeasible" for i in labelled)
    tab.cancel()
    state = job.wait(60)
    assert state.status == "cancelled"
    assert {m.version for m in s.db.store.models()} <= versions | {model_version(s.parent)}  # no new version
    models_dir = s.app.models.models_dir
    assert not models_dir.exists() or list(models_dir.iterdir()) == []  # no folder, no partial one
    assert not tab.switch_button.visible and tab.retrain_button.disabled is False


def test_a_retrain_with_too_few_labelled_scenes_is_refused_saying_how_many_are_needed(tmp_path):
    s = serve_db(tmp_path, scenes=2, label=False)
    try:
        cands = s.db.store.candidates_for_scene(s.db.store.scenes()[0].scene_id)
        s.db.store.append_labels(cands.ids[:6], ["feasible"] * 3 + ["infeasible"] * 3, "ana", source="human")
        shown: list[str] = []
        s.view.notify = lambda title, body, error=False: shown.append(body)  # type: ignore[method-assign]
        assert not s.view.gui.model_tab.retrain()
        assert s.app.models.job is None
        assert shown and "at least 2 labelled scenes" in shown[0]
    finally:
        s.app.close()
        s.browser.close()
        s.server.stop()
        s.db.store.close()


def test_the_report_tab_shows_the_figures_and_its_cases_open_in_3d(served_db):
    s = served_db
    report_tab = s.view.gui.report_tab
    thread = report_tab.build()
    assert thread is not None
    thread.join(120)
    assert report_tab.report is not None, report_tab.status.content
    assert set(report_tab.plots) == {"pr", "roc", "reliability", "confusion", "strata"}
    cases = [
        c for name in ("false_positives", "false_negatives", "label_errors") for c in report_tab.report.cases[name]
    ]
    assert cases, "the tiny untrained model gets some wrong"
    case = cases[-1]
    index = report_tab.open_case(case.candidate)
    assert index is not None and s.view.session.selected == index
    assert s.view.grasps is not None and s.view.grasps.scene_id == case.scene
    if report_tab.report.label_errors:
        report_tab.review()
        assert s.view.state.label_filter == "labelled"
        queued = {int(s.view.grasps.candidates.ids[i]) for i in s.view.session.queue}
        assert queued <= report_tab.report.label_errors
        report_tab.clear_review()
        assert s.view.session.filter.candidates is None
