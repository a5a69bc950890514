"""The CNN behind the Scorer protocol: a tiny untrained checkpoint saved and loaded like the real one."""

from __future__ import annotations

import numpy as np

from annotator.cnn_scorer import CnnScorer
from annotator.grasps import build_scene_grasps
from tests.annotator.labelled_db import tiny_checkpoint
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene


def test_scores_approach_and_crops_from_a_checkpoint(tmp_path):
    scorer = CnnScorer.load(tiny_checkpoint(tmp_path / "tiny"), GRIPPER)
    assert scorer.version and scorer.version.startswith("tiny-")
    scene = box_scene(0)
    candidates = box_candidates(scene)
    g = build_scene_grasps(scene, candidates, scorer, GRIPPER)
    assert g.score_kind == "cnn" and g.scores.shape == (len(candidates),)
    assert np.all((g.scores >= 0) & (g.scores <= 1))
    d = g.detail(3, scorer)
    assert d.crops is not None and d.crops.shape == (1, 16, 16) and d.peak_crop is not None
    v = d.v[0]
    assert np.isclose(np.linalg.norm(v), GRIPPER.approach_length_m)
    assert abs(float(v @ candidates.closing_m[3])) < 1e-6
    T = g.pose(3, scorer)
    assert np.allclose(T[:3, 2], -v / np.linalg.norm(v))


def test_the_version_names_the_weights(tmp_path):
    a = CnnScorer.load(tiny_checkpoint(tmp_path / "m"), GRIPPER).version
    assert a == CnnScorer.load(tmp_path / "m", GRIPPER).version
