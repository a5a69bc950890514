"""Failure modes: the physics-tied causes of single grasps, confident-learning label errors, and
the report over a database's held-out labelled candidates."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotator.failure_modes import CAUSES, ReportError, failure_report, grasp_causes, likely_label_errors
from annotator.retrain import RetrainConfig, retrain, retrain_recipe
from model.rectangles import GraspRectangles, candidates_from_rectangles
from store.candidates import hex_to_id
from tests.annotator.labelled_db import labelled_db, tiny_checkpoint
from tests.annotator.synthetic import GRIPPER
from tests.model.synthetic import boxes_scene, camera, scene_from_depth

F = 600.0  # focal length of tests.model.synthetic.camera(), pixels
TOP = 0.56  # depth of a 40 mm box on the 0.60 m plane


def grasps(scene, centers_uv, widths_m, angles=None, depth=TOP):
    """Candidates with centres ``centers_uv`` (N, 2) at ``depth``, closing along ``angles`` (default +u)."""
    c = np.asarray(centers_uv, dtype=np.float64)
    n = len(c)
    z = np.full(n, depth)
    rects = GraspRectangles(
        center_uv=c,
        center_m=scene.camera.lift(c, z),
        angle_rad=np.zeros(n) if angles is None else np.asarray(angles, np.float64),
        width_px=np.asarray(widths_m) * F / z,
        finger_px=np.full(n, GRIPPER.finger_width_m * F / depth),
    )
    return candidates_from_rectangles(rects, scene.camera, scene.scene_id)


def test_a_clean_grasp_across_a_lone_box_has_no_cause():
    scene = boxes_scene([(300, 200, 340, 280, 0.04)])  # 40 px = 37 mm across at 0.56 m
    _, flags = grasp_causes(scene, grasps(scene, [(319.5, 240)], [0.037]), GRIPPER)
    assert not any(flags[c][0] for c in CAUSES)


def test_a_neighbour_inside_the_open_finger_leaves_no_clearance():
    scene = boxes_scene([(300, 200, 340, 280, 0.04), (352, 200, 380, 280, 0.04)])
    values, flags = grasp_causes(scene, grasps(scene, [(319.5, 240)], [0.037]), GRIPPER)
    assert values["clearance_m"][0] == 0.0 and flags["touching_neighbours"][0]
    assert not flags["missing_depth"][0]


def test_a_neighbour_a_little_beyond_the_finger_gives_its_distance():
    # finger outer edge at 23.5 + 8 = 31.5 mm = 33.8 px from the centre; neighbour from 35.5 px
    # (33.1 mm) on: about 1.6 mm clearance
    scene = boxes_scene([(300, 200, 340, 280, 0.04), (355, 200, 380, 280, 0.04)])
    values, flags = grasp_causes(scene, grasps(scene, [(319.5, 240)], [0.037]), GRIPPER)
    assert 0.0008 < values["clearance_m"][0] < 0.003 and flags["touching_neighbours"][0]


def test_a_lower_neighbour_the_fingers_need_not_pass_is_no_obstacle():
    # a 20 mm box top lies 20 mm below the contacts: deeper than the 5 mm the pads must reach
    scene = boxes_scene([(300, 200, 340, 280, 0.04), (352, 200, 380, 280, 0.02)])
    values, flags = grasp_causes(scene, grasps(scene, [(319.5, 240)], [0.037]), GRIPPER)
    assert values["clearance_m"][0] > 0.004 and not flags["touching_neighbours"][0]


def test_holes_in_the_jaw_region_count_as_missing_depth():
    scene = boxes_scene([(300, 200, 340, 280, 0.04)], holes=[(280, 225, 360, 255)])
    values, flags = grasp_causes(scene, grasps(scene, [(319.5, 240)], [0.037]), GRIPPER)
    assert values["missing_depth"][0] > 0.9 and flags["missing_depth"][0]


def test_a_grasp_at_the_image_edge_is_near_the_border():
    scene = boxes_scene([(0, 200, 40, 280, 0.04)])
    values, flags = grasp_causes(scene, grasps(scene, [(19.5, 240)], [0.037]), GRIPPER)
    assert values["border_distance_m"][0] == 0.0 and flags["near_border"][0]


def test_the_sampler_roi_is_the_border_when_there_is_one():
    scene = boxes_scene([(300, 200, 340, 280, 0.04)])
    c = grasps(scene, [(319.5, 240)], [0.037])
    inside = {"roi": {"polygons_uv": [[[290, 100], [400, 100], [400, 400], [290, 400]]]}}
    roi_c = type(c)(**{k: getattr(c, k) for k in c.ARRAY_FIELDS}, scene_id=c.scene_id, sampler=inside)
    near, _ = grasp_causes(scene, roi_c, GRIPPER)
    far, _ = grasp_causes(scene, c, GRIPPER)
    assert near["border_distance_m"][0] < 0.002 < far["border_distance_m"][0]


def test_a_tilted_plane_gives_its_tilt():
    cam = camera()
    u = np.arange(cam.width, dtype=np.float64)[None, :].repeat(cam.height, 0)
    slope = np.tan(np.radians(40))
    depth = 0.6 / (1 - slope * (u - cam.cx) / cam.fx)  # the plane z = 0.6 + slope * x
    scene = scene_from_depth(depth.astype(np.float32), cam)
    c = grasps(scene, [(cam.cx, cam.cy)], [0.03], depth=0.6)
    values, flags = grasp_causes(scene, c, GRIPPER)
    assert values["tilt_deg"][0] == pytest.approx(40, abs=1.5) and flags["tilted_surface"][0]


def test_widths_near_the_gripper_limits_are_flagged():
    scene = boxes_scene([(300, 200, 340, 280, 0.04)])
    c = grasps(scene, [(319.5, 240)] * 3, [0.058, 0.03, 0.009])
    _, flags = grasp_causes(scene, c, GRIPPER)
    assert flags["width_near_limit"].tolist() == [True, False, True]


def test_confident_learning_flags_confident_contradictions_most_confident_first():
    scores = np.array([0.9, 0.8, 0.2, 0.1, 0.95, 0.05, 0.6])
    labels = np.array([1, 1, 0, 0, 0, 1, 0])
    order, margin, thresholds = likely_label_errors(scores, labels)
    assert thresholds["feasible"] == pytest.approx((0.9 + 0.8 + 0.05) / 3)  # 0.583
    assert thresholds["infeasible"] == pytest.approx((0.8 + 0.9 + 0.05 + 0.4) / 4)  # 0.5375
    # 5: feasible with 1 - p = 0.95 (margin 0.41); 4: infeasible at 0.95 (0.37); 6: at 0.6 (0.02)
    assert order.tolist() == [5, 4, 6]
    t1 = (0.9 + 0.8 + 0.05) / 3
    assert margin == pytest.approx([0.95 - 0.5375, 0.95 - t1, 0.6 - t1])


# --- the report over a database -----------------------------------------------------------------


@pytest.fixture(scope="module")
def report_db(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report")
    db = labelled_db(folder / "db", scenes=5)
    result = retrain(
        db.store, folder / "m1", tiny_checkpoint(folder / "p"), RetrainConfig(train=retrain_recipe(epochs=1, threads=1))
    )
    return db, result


def test_the_report_judges_the_held_out_scenes_only(report_db):
    db, result = report_db
    report = failure_report(db.store, result.checkpoint)
    out = report.to_dict()
    json.dumps(out, allow_nan=False)
    c = out["confusion"]
    assert sum(c.values()) == out["counts"]["candidates"] == result.split["validation"]["crops"]
    assert "held out" in out["scope"]
    per_scene = out["per_scene"]
    assert sum(v["candidates"] for v in per_scene.values()) == out["counts"]["candidates"]
    assert sum(v["false_positives"] for v in per_scene.values()) == c["false_positive"]
    everything = failure_report(db.store, result.checkpoint, scope="all").to_dict()
    assert everything["counts"]["candidates"] == 12 * len(db.candidates)


def test_each_cause_group_lists_ids_of_its_errors_that_exist_in_the_db(report_db):
    db, result = report_db
    out = failure_report(db.store, result.checkpoint, scope="all", threshold=0.5).to_dict()
    fp, fn = set(out["errors"]["false_positives"]), set(out["errors"]["false_negatives"])
    known = {int(i) for c in db.candidates for i in c.ids}
    explained = set()
    for name, group in out["causes"].items():
        assert set(group["false_positives"]["ids"]) <= fp and set(group["false_negatives"]["ids"]) <= fn
        assert group["false_positives"]["count"] == len(group["false_positives"]["ids"])
        if name != "none_of_these":
            explained |= set(group["false_positives"]["ids"]) | set(group["false_negatives"]["ids"])
    assert (
        explained
        | set(out["causes"]["none_of_these"]["false_positives"]["ids"])
        | set(out["causes"]["none_of_these"]["false_negatives"]["ids"])
        == fp | fn
    )
    assert {hex_to_id(h) for h in fp | fn} <= known
    # the wide grasps (contacts on the floor) are flagged as touching and beyond the stroke
    assert out["causes"]["width_near_limit"]["candidates"] == 6 * len(db.candidates)


def test_a_label_contradicting_the_models_most_confident_score_is_a_likely_label_error(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=3)
    model = tiny_checkpoint(tmp_path / "p")
    before = failure_report(db.store, model, scope="all")
    top = int(np.argmax(before.score))  # scored at least the mean of any class: past t_feasible
    target = int(before.labels.ids[top])
    db.store.append_label(target, "infeasible", "ana")  # ana's current label is now infeasible
    errors = failure_report(db.store, model, scope="all").to_dict()["label_errors"]
    rows = {hex_to_id(r["id"]): r for r in errors["candidates"]}
    assert target in rows
    assert rows[target]["label"] == "infeasible" and rows[target]["operators"] == "ana"
    assert rows[target]["score"] == pytest.approx(before.score[top], abs=1e-4)
    assert errors["count"] == len(errors["candidates"])


def test_cross_validation_scores_every_label_out_of_fold(report_db):
    db, result = report_db
    report = failure_report(db.store, result.checkpoint, folds=2, fold_epochs=1, threads=1)
    out = report.to_dict()
    assert out["counts"]["candidates"] == 12 * len(db.candidates)
    assert "out-of-fold" in out["scope"]
    assert np.all((report.score >= 0) & (report.score <= 1))
    plain = failure_report(db.store, result.checkpoint, scope="all")
    assert not np.allclose(np.sort(report.score), np.sort(plain.score))  # other models scored them


def test_no_labelled_candidates_in_scope_is_one_clear_error(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=2, label=False)
    with pytest.raises(ReportError, match="no labelled candidates in scope"):
        failure_report(db.store, tiny_checkpoint(tmp_path / "p"))
