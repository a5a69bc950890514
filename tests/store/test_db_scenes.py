"""Scenes, candidates (exact round trip of the struct of arrays) and relinking moved files."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from store.db import LabelStore, NotFoundError, StoreError
from store.db.relink import ensenso_scene_ids
from store.read import read_scene
from tests.conftest import ENSENSO_ZIP, require_real
from tests.store.db_helpers import make_candidates, make_scene


def test_scene_record_round_trip(store):
    scene = make_scene(3)
    assert store.add_scene(scene) == scene.scene_id
    record = store.scene(scene.scene_id)
    assert record.content_hash == scene.source.content_hash
    assert record.camera == scene.camera.to_dict()
    assert (record.width, record.height, record.format) == (scene.width, scene.height, "synthetic")
    assert store.add_scene(scene) == scene.scene_id and len(store.scenes()) == 1


def test_candidates_round_trip_exactly(store):
    scene_id = store.add_scene(make_scene(0))
    candidates = make_candidates(scene_id, 50, sampler={"friction": 0.3, "seed": np.int64(7)})
    assert store.add_candidates(candidates) == 50
    back = store.candidates_for_scene(scene_id)
    order = np.argsort(candidates.ids)
    for name in candidates.ARRAY_FIELDS:
        a, b = getattr(candidates, name)[order], getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert back.sampler == {"friction": 0.3, "seed": 7}


def test_add_candidates_is_idempotent_and_counts_new_ones(store):
    scene_id = store.add_scene(make_scene(0))
    candidates = make_candidates(scene_id, 30)
    assert store.add_candidates(candidates.subset(slice(0, 20))) == 20
    assert store.add_candidates(candidates) == 10
    assert store.add_candidates(candidates) == 0
    assert len(store.candidates_for_scene(scene_id)) == 30
    assert store.db.execute("SELECT count(*) FROM sampler_params").fetchone()[0] == 1


def test_candidates_need_their_scene(store):
    with pytest.raises(NotFoundError, match="scene"):
        store.add_candidates(make_candidates("0123456789abcdef", 3))


def test_an_id_of_another_scene_is_refused(store):
    a = store.add_scene(make_scene(0))
    b = store.add_scene(make_scene(1))
    candidates = make_candidates(a, 5)
    store.add_candidates(candidates)
    stolen = make_candidates(b, 5)
    stolen = type(stolen)(**{**stolen.arrays(), "ids": candidates.ids}, scene_id=b)
    with pytest.raises(StoreError, match="another scene"):
        store.add_candidates(stolen)
    assert len(store.candidates_for_scene(b)) == 0


def test_non_finite_geometry_is_refused(store):
    scene_id = store.add_scene(make_scene(0))
    candidates = make_candidates(scene_id, 4)
    candidates.width_m[2] = np.nan
    with pytest.raises(StoreError, match="row 2"):
        store.add_candidates(candidates)


def test_known_scene_with_no_candidates_is_empty(store):
    scene_id = store.add_scene(make_scene(0))
    assert len(store.candidates_for_scene(scene_id)) == 0
    with pytest.raises(NotFoundError):
        store.candidates_for_scene("nope")


def test_relink_finds_a_moved_file_by_content_hash(tmp_path):
    original = tmp_path / "captures" / "bin1.zip"
    original.parent.mkdir()
    original.write_bytes(b"ensenso capture bytes" * 50)
    other = tmp_path / "captures" / "bin2.zip"
    other.write_bytes(b"another capture" * 50)
    with LabelStore.open(tmp_path / "a.db") as store:
        moved_id = store.add_scene(make_scene(0, path=original))
        kept_id = store.add_scene(make_scene(1, path=other))
        archive = tmp_path / "archive" / "2026"
        archive.mkdir(parents=True)
        (archive / "decoy.zip").write_bytes(b"x" * original.stat().st_size)  # same size, other bytes
        shutil.move(original, archive / "renamed.zip")
        assert [s.scene_id for s in store.missing_scenes()] == [moved_id]
        (result,) = store.relink(tmp_path / "archive")
        assert (result.scene_id, result.old_path, result.new_path) == (moved_id, original, archive / "renamed.zip")
        assert store.scene(moved_id).path == archive / "renamed.zip"
        assert store.scene(kept_id).path == other
        assert store.missing_scenes() == []
        assert store.relink(tmp_path / "archive") == []


def test_relink_of_a_relative_folder_records_an_absolute_path(tmp_path, monkeypatch):
    original = tmp_path / "bin1.zip"
    original.write_bytes(b"ensenso capture bytes" * 50)
    with LabelStore.open(tmp_path / "a.db") as store:
        scene_id = store.add_scene(make_scene(0, path=original))
        (tmp_path / "moved").mkdir()
        shutil.move(original, tmp_path / "moved" / "bin1.zip")
        monkeypatch.chdir(tmp_path)
        (result,) = store.relink("moved")
        assert result.new_path == tmp_path / "moved" / "bin1.zip"
        monkeypatch.chdir("/")
        assert store.scene(scene_id).path == tmp_path / "moved" / "bin1.zip"
        assert store.missing_scenes() == []


def test_relink_of_a_missing_folder_is_an_error(tmp_path):
    with LabelStore.open(tmp_path / "a.db") as store, pytest.raises(NotFoundError):
        store.relink(tmp_path / "nowhere")


def _ensenso_like_zip(path, base="cap", extra=b""):
    import zipfile

    with zipfile.ZipFile(path, "w") as archive:
        for name, data in (
            (f"{base}_left.png", b"L" + extra),
            (f"{base}_right.png", b"R"),
            (f"{base}_calib.json", b"{}"),
        ):
            archive.writestr(name, data)
    return path


def test_relink_finds_an_ensenso_file_camera_by_its_members(tmp_path):
    from dataclasses import replace

    from store.db.relink import ensenso_scene_ids
    from store.readers.common import sha256_bytes

    old = _ensenso_like_zip(tmp_path / "old.zip")
    scene = make_scene(0, path=old)
    source = replace(scene.source, format="ensenso-filecamera", content_hash=sha256_bytes(b"L", b"R", b"{}"))
    scene = replace(scene, source=source)
    assert ensenso_scene_ids(old) == [scene.scene_id]
    with LabelStore.open(tmp_path / "a.db") as store:
        store.add_scene(scene)
        new_dir = tmp_path / "moved"
        new_dir.mkdir()
        _ensenso_like_zip(new_dir / "other.zip", extra=b"different")
        old.rename(new_dir / "renamed.zip")
        (result,) = store.relink(new_dir)
        assert result.new_path == new_dir / "renamed.zip"


@pytest.mark.real_data
def test_relink_hashes_a_real_ensenso_capture_as_its_reader_does(tmp_path):
    real = read_scene(require_real(ENSENSO_ZIP))
    assert ensenso_scene_ids(ENSENSO_ZIP) == [real.scene_id]
    copy = tmp_path / "a.zip"
    shutil.copy(ENSENSO_ZIP, copy)
    with LabelStore.open(tmp_path / "a.db") as store:
        store.add_scene(replace(real, source=replace(real.source, path=copy)))
        (tmp_path / "later").mkdir()
        copy.rename(tmp_path / "later" / "b.zip")
        (result,) = store.relink(tmp_path / "later")
        assert result.new_path == tmp_path / "later" / "b.zip"
