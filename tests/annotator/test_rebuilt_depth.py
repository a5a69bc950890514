"""Issue 17, item 5: a scene whose depth is rebuilt (another matcher) keeps its candidates and labels."""

from __future__ import annotations

import dataclasses
import zipfile

import numpy as np
import pytest

from annotator.labels import LabelBook
from bench.matcher import load_capture
from cli.serve import DEFAULT_GRIPPER
from model.gripper import Gripper
from model.sampling import SamplerConfig, sample_candidates
from store.db import LabelStore
from store.read import read_scene
from store.readers import ensenso
from store.readers.common import sha256_bytes
from tests.conftest import ENSENSO_ZIP, require_real

pytestmark = pytest.mark.real_data


def _old_depth(scene):
    """The scene as the reader built it before issue 17 (no padding, 5 px window, no filling)."""
    left, right, calib = load_capture(ENSENSO_ZIP)
    old = ensenso.MatcherSettings(block_size=5, fill=False, pad=False)
    depth, valid, _ = ensenso.reconstruct(left, right, dataclasses.replace(calib, min_disparity=-190), old)
    return dataclasses.replace(scene, depth=depth, valid=valid)


def test_rebuilt_depth_keeps_the_scene_its_candidates_and_labels(tmp_path):
    new = read_scene(require_real(ENSENSO_ZIP))
    with zipfile.ZipFile(ENSENSO_ZIP) as archive:
        capture = ensenso.captures_in(archive.namelist())[0]
        raw = [archive.read(n) for n in (capture.left, capture.right, capture.calib)]
    assert new.source.content_hash == sha256_bytes(*raw)  # identity = the raw files, not the depth
    old = _old_depth(new)
    assert old.scene_id == new.scene_id and not np.array_equal(old.valid, new.valid)
    gripper = Gripper.load(DEFAULT_GRIPPER)
    config = SamplerConfig()
    with LabelStore.open(tmp_path / "labels.db") as store:
        book = LabelBook(store)
        before = sample_candidates(old, gripper, config)
        book.register(old, before)
        labelled = before.ids[:5].tolist()
        for cid in labelled:
            book.label(cid, "feasible", "ana")
        after = sample_candidates(new, gripper, config)
        book.register(new, after)
        stored = set(store.candidates_for_scene(new.scene_id).ids.tolist())
        assert set(before.ids.tolist()) <= stored and set(after.ids.tolist()) <= stored
        assert len(set(after.ids.tolist()) - set(before.ids.tolist())) > 0  # new candidates beside the old
        assert store.current_labels(new.scene_id) == {cid: "feasible" for cid in labelled}
        assert len(store.scenes()) == 1
