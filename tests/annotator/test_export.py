"""Exports of labelled grasps: crops at a fixed metric scale aligned to the jaw axis with their
provenance (a dataset ``binpick train`` reads), Cornell rectangles, the exports table, refusals."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from annotator.export import ExportError, export_cornell, export_crops
from annotator.labelled_data import LabelRule
from model.crops import CropConfig, extract_crops
from model.data import load_stage, read_meta
from model.rectangles import read_cornell, rectangles_from_cornell
from store.errors import ConfigError, SceneFormatError
from store.read import read_scene
from tests.annotator.labelled_db import TINY_CROP, labelled_db
from tests.annotator.synthetic import GRIPPER


@pytest.fixture
def db(tmp_path):
    return labelled_db(tmp_path / "db", scenes=3)


def sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_crops_export_is_a_training_dataset_with_the_db_labels(db, tmp_path):
    result = export_crops(db.store, tmp_path / "ex", TINY_CROP, gripper=GRIPPER.to_dict())
    data = load_stage(tmp_path / "ex", 1)
    assert len(data) == result.count == 36
    assert read_meta(tmp_path / "ex").crop == TINY_CROP.to_dict()
    with np.load(tmp_path / "ex" / "stage1" / "shard-00000.npz") as z:
        ids, label, operator = z["candidate_id"], z["label"], z["operator"]
        scene_hash, scene = z["scene_hash"], z["scene"]
    current = db.store.current_labels()
    assert [current[i] for i in ids.tolist()] == np.where(label == 1, "feasible", "infeasible").tolist()
    assert set(operator.tolist()) == {"ana"}
    records = {r.scene_id: r for r in db.store.scenes()}
    assert all(records[s].content_hash == h for s, h in zip(scene.tolist(), scene_hash.tolist(), strict=True))


def test_exported_crops_are_the_models_crops_at_metric_scale_along_the_jaw(db, tmp_path):
    export_crops(db.store, tmp_path / "ex", TINY_CROP)
    with np.load(tmp_path / "ex" / "stage1" / "shard-00000.npz") as z:
        crops, ids, c2i, center_uv, angle = (
            z["crops"],
            z["candidate_id"],
            z["crop_to_image"],
            z["center_uv"],
            z["angle_rad"],
        )
        center_z = z["center_m"][:, 2].astype(np.float64)
    first = db.candidates[0]
    order = np.argsort(first.ids)
    rows = np.flatnonzero(np.isin(ids, first.ids))
    scene = read_scene(db.scene_paths[0])
    expected = extract_crops(scene, first.subset(order), TINY_CROP)
    by_id = dict(zip(ids[rows].tolist(), rows.tolist(), strict=True))
    got = crops[[by_id[i] for i in first.ids[order].tolist()]]
    np.testing.assert_allclose(got.astype(np.float32), expected.images, atol=1e-3)
    # crop centre -> grasp centre; crop +x -> the closing direction, |step| = metric size of a crop pixel
    s = TINY_CROP.size_px
    centre = np.einsum("nij,j->ni", c2i[:, :, :2], [(s - 1) / 2] * 2) + c2i[:, :, 2]
    np.testing.assert_allclose(centre, center_uv, atol=1e-3)
    step = c2i[:, :, 0]
    np.testing.assert_allclose(np.arctan2(step[:, 1], step[:, 0]), angle, atol=1e-5)
    metres_per_crop_px = TINY_CROP.extent / s  # at every grasp centre's depth z: fx / z pixels per metre
    fx = scene.camera.fx  # type: ignore[union-attr]
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), metres_per_crop_px * fx / center_z, rtol=1e-5)


def test_the_manifest_holds_provenance_and_hashes_and_is_in_the_exports_table(db, tmp_path):
    result = export_crops(db.store, tmp_path / "ex", TINY_CROP, model={"path": "m", "version": "m-1"})
    manifest = json.loads((tmp_path / "ex" / "manifest.json").read_text())
    assert manifest["format"] == "binpick-labelled-crops" and manifest["model"]["version"] == "m-1"
    assert manifest["label_rule"] == {"sources": ["human", "import"], "disagreements": "exclude"}
    assert manifest["counts"]["labelled"] == 36 and len(manifest["scenes"]) == 3
    for f in manifest["files"]:
        assert sha256(tmp_path / "ex" / f["path"]) == f["sha256"]
    assert {s["content_hash"] for s in manifest["scenes"]} == {r.content_hash for r in db.store.scenes()}
    (row,) = db.store.exports()
    assert row.id == result.export_id and row.sha256 == sha256(tmp_path / "ex" / "manifest.json")
    assert row.what == "binpick-labelled-crops" and row.count == 36


def test_crops_are_split_into_shards_in_order(db, tmp_path):
    result = export_crops(db.store, tmp_path / "ex", TINY_CROP, shard_size=10)
    assert [f["count"] for f in result.files[1:]] == [10, 10, 10, 6]
    assert len(load_stage(tmp_path / "ex", 1)) == 36


def test_one_scene_only(db, tmp_path):
    scene_id = db.candidates[1].scene_id
    result = export_crops(db.store, tmp_path / "ex", TINY_CROP, scene_id=scene_id)
    assert result.count == 12
    assert set(load_stage(tmp_path / "ex", 1).scene.tolist()) == {scene_id}


def test_cornell_rectangles_give_back_the_feasible_grasps(db, tmp_path):
    result = export_cornell(db.store, tmp_path / "cornell")
    manifest = json.loads((tmp_path / "cornell" / "manifest.json").read_text())
    assert result.count == 36 and len(manifest["scenes"]) == 3
    by_scene = {c.scene_id: c for c in db.candidates}
    for entry in manifest["scenes"]:  # a loop over scenes
        candidates = by_scene[entry["scene_id"]]
        cpos = read_cornell(tmp_path / "cornell" / entry["files"]["cpos"]["path"])
        assert len(cpos) == entry["files"]["cpos"]["count"] == 6
        feasible = candidates.subset(np.arange(6))
        by_id = {f"{int(i) & (2**64 - 1):016x}": k for k, i in enumerate(feasible.ids)}
        order = [by_id[h] for h in entry["files"]["cpos"]["candidates"]]
        scene = read_scene(entry["path"])
        rects = rectangles_from_cornell(cpos, scene.camera, feasible.center_m[order, 2])
        np.testing.assert_allclose(rects.center_uv, feasible.center_uv[order], atol=1e-3)
        np.testing.assert_allclose(rects.width_px, feasible.width_px[order], atol=1e-3)
    assert db.store.exports()[0].what == "binpick-cornell-rectangles"


def test_cornell_without_negatives_writes_cpos_only(db, tmp_path):
    result = export_cornell(db.store, tmp_path / "c", negatives=False)
    assert result.count == 18 and all(f["path"].endswith("cpos.txt") for f in result.files)


def test_nothing_labelled_is_one_clear_error_and_writes_nothing(tmp_path):
    empty = labelled_db(tmp_path / "db", scenes=1, label=False)
    with pytest.raises(ExportError, match="no labelled candidates in DB"):
        export_crops(empty.store, tmp_path / "ex", TINY_CROP)
    with pytest.raises(ExportError, match="no labelled candidates in DB"):
        export_cornell(empty.store, tmp_path / "ex", LabelRule(sources=("robot",)))
    assert not (tmp_path / "ex").exists() and empty.store.exports() == []


def test_pixel_scaled_crops_and_used_folders_are_refused(db, tmp_path):
    with pytest.raises(ConfigError, match="fixed metric scale"):
        export_crops(db.store, tmp_path / "ex", CropConfig(size_px=16, extent=40.0, scale="pixel"))
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "x").write_text("keep")
    with pytest.raises(ExportError, match="already exists"):
        export_cornell(db.store, tmp_path / "used")


def test_a_scene_missing_halfway_leaves_no_partial_export(db, tmp_path):
    db.scene_paths[2].unlink()
    with pytest.raises(SceneFormatError, match=r"box-2\.png"):
        export_crops(db.store, tmp_path / "ex", TINY_CROP)
    assert not (tmp_path / "ex").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".ex")]
    assert db.store.exports() == []


@pytest.mark.parametrize(
    "export", [lambda store, out: export_crops(store, out, TINY_CROP), export_cornell], ids=["crops", "cornell"]
)
def test_an_export_the_database_cannot_record_leaves_no_folder(db, tmp_path, export):
    from store.db import StoreError

    db.store._read("PRAGMA query_only = 1")  # a read-only database: the export's record is refused
    with pytest.raises(StoreError):
        export(db.store, tmp_path / "ex")
    assert not (tmp_path / "ex").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".ex")]
