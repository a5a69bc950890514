"""A synthetic heap is known by its ground-truth sidecar, and gets its heap height from it."""

from __future__ import annotations

from store.synthetic import SYNTHETIC_HEAP_HEIGHT_M, ground_truth_path, heap_height_m, is_synthetic_heap


def test_a_scene_with_a_ground_truth_sidecar_is_a_synthetic_heap_of_its_height(tmp_path):
    scene = tmp_path / "tee-00003.tif"
    scene.write_bytes(b"")
    assert ground_truth_path(scene) == tmp_path / "tee-00003.gt.json"
    assert not is_synthetic_heap(scene) and heap_height_m(scene) is None
    ground_truth_path(scene).write_text("{}")
    assert is_synthetic_heap(str(scene)) and heap_height_m(scene) == SYNTHETIC_HEAP_HEIGHT_M


def test_a_folder_named_like_a_sidecar_is_no_sidecar(tmp_path):
    (tmp_path / "capture.gt.json").mkdir()
    assert heap_height_m(tmp_path / "capture.zip") is None
