"""Stage-1 retraining from the database's labels: the label rule, the split by scene, the new
checkpoint and its registration, predictions of the new version, and clear refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from safetensors.torch import load_file

from annotator.cross_validation import out_of_fold_scores, scene_folds
from annotator.failure_modes import held_out_scenes
from annotator.labelled_data import LabelRule, labelled_crops, training_labels
from annotator.retrain import RetrainConfig, RetrainError, retrain, retrain_recipe
from model.checkpoint import model_version, read_meta
from model.crops import CropConfig
from store.errors import ConfigError, SceneFormatError
from tests.annotator.labelled_db import TINY_CROP, add_box_scene, labelled_db, tiny_checkpoint
from tests.annotator.synthetic import GRIPPER

FAST = RetrainConfig(train=retrain_recipe(epochs=1, batch_size=16, threads=1))


@pytest.fixture(scope="module")
def retrained(tmp_path_factory):
    """One retrain on 5 labelled scenes plus one unlabelled scene (scored, never trained on)."""
    folder = tmp_path_factory.mktemp("retrain")
    db = labelled_db(folder / "db", scenes=5)
    add_box_scene(db.store, folder / "db", seed=5)
    parent = tiny_checkpoint(folder / "parent")
    result = retrain(db.store, folder / "m1", parent, FAST)
    return db, parent, result


# --- the label rule -----------------------------------------------------------------------------


def test_training_labels_take_each_candidates_current_label(tmp_path):
    db = labelled_db(tmp_path, scenes=1, per_scene=6)
    ids = db.candidates[0].ids
    s = db.store
    s.append_label(ids[0], "infeasible", "ana")  # ana changes her mind: infeasible is current
    s.append_label(ids[1], "infeasible", "bob")  # bob disagrees with ana (feasible): disputed
    s.append_label(ids[2], "skip", "ana")  # a skip replaces ana's label: no opinion left
    s.append_label(ids[3], "feasible", "ana")
    s.undo_last("ana", candidate_id=int(ids[3]))  # undone: back to infeasible
    s.append_labels(ids[4:5], ["feasible"], "sim", source="synthetic")  # not a human label
    line = json.dumps({"candidate": f"{int(ids[5]) & (2**64 - 1):016x}", "label": "infeasible", "operator": "old"})
    s.import_labels([line])  # source "import": people's labels from another tool count
    labels = training_labels(s)
    got = dict(zip(labels.ids.tolist(), labels.label.tolist(), strict=True))
    assert got[int(ids[0])] == 0
    assert int(ids[1]) not in got and int(ids[2]) not in got
    assert got[int(ids[3])] == 0
    assert got[int(ids[4])] == 0  # ana's infeasible; the synthetic feasible does not count
    assert labels.left_out == {"disputed": 1, "tied": 0, "skip_only": 1}
    assert set(labels.operators.tolist()) == {"ana", "ana,old"}
    assert labels.sources[labels.ids == ids[5]][0] in ("human,import", "import,human")
    synthetic = training_labels(s, LabelRule(sources=("synthetic",)))
    assert synthetic.ids.tolist() == [int(ids[4])] and synthetic.label.tolist() == [1]


def test_majority_rule_keeps_the_larger_vote_and_drops_ties(tmp_path):
    db = labelled_db(tmp_path, scenes=1, per_scene=4)
    ids = db.candidates[0].ids  # ana: feasible, feasible, infeasible, infeasible
    db.store.append_label(ids[0], "infeasible", "bob")  # 1 : 1 tie
    db.store.append_label(ids[1], "infeasible", "bob")
    db.store.append_label(ids[1], "infeasible", "cy")  # 1 feasible : 2 infeasible
    labels = training_labels(db.store, LabelRule(disagreements="majority"))
    got = dict(zip(labels.ids.tolist(), labels.label.tolist(), strict=True))
    assert int(ids[0]) not in got and got[int(ids[1])] == 0
    assert labels.operators[labels.ids == ids[1]][0] == "bob,cy"
    assert labels.left_out["tied"] == 1


def test_sources_and_rule_values_are_checked():
    with pytest.raises(ConfigError, match="unknown source 'people'"):
        LabelRule(sources=("people",))
    with pytest.raises(ConfigError, match="disagreements"):
        LabelRule(disagreements="vote")  # type: ignore[arg-type]


# --- the retrained model ------------------------------------------------------------------------


def test_the_new_model_is_registered_with_its_parent(retrained):
    db, parent, result = retrained
    versions = {m.version: m for m in db.store.models()}
    assert result.parent_version in versions and result.version in versions
    child = versions[result.version]
    assert child.parent_version == result.parent_version == model_version(parent)
    assert child.checkpoint_path == str(result.checkpoint.resolve())
    assert child.metrics["stage1"]["count"] == result.split["validation"]["crops"]
    assert child.config["crop"] == TINY_CROP.to_dict()


def test_the_split_is_by_scene_and_recorded_in_the_checkpoint(retrained):
    db, _, result = retrained
    info = read_meta(result.checkpoint)["training"]["retrain"]
    train, val = set(info["train_scenes"]), set(info["validation_scenes"])
    assert train and val and not train & val
    assert train | val == {c.scene_id for c in db.candidates}  # the unlabelled scene is in neither
    assert result.split["validation"]["crops"] == 12 * len(val)
    assert info["label_rule"] == {"sources": ["human", "import"], "disagreements": "exclude"}


def test_fine_tuning_starts_from_the_parent_and_changes_the_quality_head(retrained):
    _, parent, result = retrained
    before = load_file(str(parent / "model.safetensors"))
    after = load_file(str(result.checkpoint / "model.safetensors"))
    assert before.keys() == after.keys()
    changed = [k for k in before if k.startswith(("extractor", "quality")) and not before[k].equal(after[k])]
    assert changed
    decoder = [k for k in before if k.startswith("pose_decoder")]
    assert decoder and all(before[k].equal(after[k]) for k in decoder)  # stage 2 carried over
    assert "carried over" in read_meta(result.checkpoint)["training"]["retrain"]["pose_decoder"]


def test_every_candidate_of_every_scene_gets_a_prediction_of_the_new_version(retrained):
    db, _, result = retrained
    ids, scores, _ = db.store.predictions(result.version)
    every = db.store.db.execute("SELECT id FROM candidates ORDER BY id").fetchall()
    assert ids.tolist() == [r[0] for r in every] and len(ids) == 6 * 12 == result.predictions
    assert np.all((scores >= 0) & (scores <= 1))


def test_the_summary_is_strict_json(retrained):
    _, _, result = retrained
    json.dumps(result.to_dict(), allow_nan=False)


def test_from_scratch_needs_crop_and_gripper_and_trains_stage_1_only(tmp_path):
    with pytest.raises(ConfigError, match="gripper"):
        RetrainConfig(scratch=True)
    db = labelled_db(tmp_path / "db", scenes=3)
    crop = CropConfig.for_gripper(GRIPPER.opening_max_m, size_px=16)
    config = RetrainConfig(train=retrain_recipe(True, epochs=1, batch_size=16, threads=1), scratch=True, crop=crop,
                           gripper=GRIPPER, widths=(2, 2, 4, 4), score_all=False)  # fmt: skip
    result = retrain(db.store, tmp_path / "fresh", None, config)
    assert result.parent_version is None and result.predictions == 0
    assert read_meta(result.checkpoint)["stages"] == [1]
    assert db.store.model(result.version).parent_version is None


# --- refusals, nothing half-written -------------------------------------------------------------


def test_no_labels_is_one_clear_error_and_writes_nothing(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=2, label=False)
    parent = tiny_checkpoint(tmp_path / "parent")
    with pytest.raises(RetrainError, match="no labelled candidates in DB"):
        retrain(db.store, tmp_path / "m", parent, FAST)
    assert not (tmp_path / "m").exists() and db.store.models() == []


def test_labels_of_one_class_are_refused(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=2, label=False)
    db.store.append_labels(db.candidates[0].ids, ["feasible"] * 12, "ana", source="human")
    with pytest.raises(RetrainError, match="one class only"):
        retrain(db.store, tmp_path / "m", tiny_checkpoint(tmp_path / "p"), FAST)


def test_a_crop_configuration_other_than_the_parents_is_refused(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=2)
    other = CropConfig(size_px=16, extent=0.2)
    with pytest.raises(ConfigError, match=r"crop\.extent: checkpoint 0\.09, expected 0\.2"):
        retrain(db.store, tmp_path / "m", tiny_checkpoint(tmp_path / "p"), RetrainConfig(crop=other))
    assert not (tmp_path / "m").exists()


def test_an_existing_output_folder_is_refused(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=2)
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "keep.txt").write_text("mine")
    with pytest.raises(RetrainError, match="already exists"):
        retrain(db.store, tmp_path / "m", tiny_checkpoint(tmp_path / "p"), FAST)
    assert [p.name for p in (tmp_path / "m").iterdir()] == ["keep.txt"]


def test_a_missing_scene_file_names_the_file_and_the_relink_command(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=2)
    db.scene_paths[1].rename(tmp_path / "moved.png")
    with pytest.raises(SceneFormatError, match=r"box-1\.png.*binpick db relink"):
        retrain(db.store, tmp_path / "m", tiny_checkpoint(tmp_path / "p"), FAST)
    assert not (tmp_path / "m").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# --- cross-validation by scene ------------------------------------------------------------------


def test_scene_folds_keep_scenes_whole_and_balanced():
    scenes = np.repeat([f"s{k}" for k in range(7)], [3, 1, 4, 1, 5, 9, 2])
    fold = scene_folds(scenes, 3)
    assert set(fold.tolist()) == {0, 1, 2}
    for s in np.unique(scenes):
        assert len(set(fold[scenes == s].tolist())) == 1
    per_fold = [len(set(scenes[fold == f].tolist())) for f in range(3)]
    assert sorted(per_fold) == [2, 2, 3]
    assert scene_folds(scenes, 10).max() == 6  # at most one fold per scene
    with pytest.raises(RetrainError, match="at least 2 labelled scenes"):
        scene_folds(np.array(["a", "a"]), 2)


def test_out_of_fold_scores_come_from_fine_tunes_that_never_saw_the_scene(tmp_path, monkeypatch):
    import model.train

    db = labelled_db(tmp_path / "db", scenes=4)
    labels = training_labels(db.store)
    cut = labelled_crops(db.store, labels, TINY_CROP)
    seen: list[set[str]] = []
    real = model.train.train_stage

    def recording(net, data, config, **kwargs):
        seen.append(set(data.scene.tolist()))
        assert config.val_fraction == 0.0  # every crop of the other folds trains
        return real(net, data, config, **kwargs)

    monkeypatch.setattr(model.train, "train_stage", recording)
    parent = tiny_checkpoint(tmp_path / "p")
    scores = out_of_fold_scores(parent, cut.crops, labels.label, labels.scene_id, folds=2, epochs=1, threads=1)
    assert np.all(np.isfinite(scores)) and np.all((scores >= 0) & (scores <= 1))
    fold = scene_folds(labels.scene_id, 2)
    for f, trained_on in enumerate(seen):
        assert trained_on.isdisjoint(labels.scene_id[fold == f].tolist())
    assert len(seen) == 2


def test_a_chain_of_retrains_keeps_its_validation_scenes_unseen(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=5)
    first = retrain(db.store, tmp_path / "m1", tiny_checkpoint(tmp_path / "p"), FAST)
    second = retrain(db.store, tmp_path / "m2", first.checkpoint, FAST)
    info1 = read_meta(first.checkpoint)["training"]["retrain"]
    info2 = read_meta(second.checkpoint)["training"]["retrain"]
    assert info2["validation_scenes"] == info1["validation_scenes"]
    assert info2["validation_scenes_seen_by_ancestors"] == []
    assert set(info1["train_scenes"]) <= set(info2["trained_on_scenes"])
    assert db.store.model(second.version).parent_version == first.version


def test_scenes_an_ancestor_trained_on_are_never_held_out(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=5)
    first = retrain(db.store, tmp_path / "m1", tiny_checkpoint(tmp_path / "p"), FAST)
    other_seed = RetrainConfig(train=retrain_recipe(epochs=1, batch_size=16, threads=1, seed=7), score_all=False)
    second = retrain(db.store, tmp_path / "m2", first.checkpoint, other_seed)
    meta = read_meta(second.checkpoint)
    info = meta["training"]["retrain"]
    held = held_out_scenes(meta)
    assert held is not None
    assert set(held) == set(info["validation_scenes"]) - set(info["trained_on_scenes"])
    assert info["validation_scenes_seen_by_ancestors"]  # seed 7 holds out a scene seed 0 trained on
    assert set(info["validation_scenes_seen_by_ancestors"]) == set(info["validation_scenes"]) - set(held)
