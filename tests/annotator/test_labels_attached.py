"""Labels stay attached across a sampler or guard change: stored candidates are reused on reload."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from annotator.catalog import SceneCatalog, SceneEntry
from annotator.grasps import SamplerQualityScorer
from annotator.labels import LabelBook
from store.db import LabelStore
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene


def _catalog(store: LabelStore, sampler) -> SceneCatalog:
    entries = [SceneEntry("box", scene=box_scene(0))]
    return SceneCatalog(entries, None, sampler, SamplerQualityScorer(GRIPPER), GRIPPER, LabelBook(store))


def test_labels_made_before_a_sampler_change_are_still_shown_and_counted(tmp_path):
    store = LabelStore.open(tmp_path / "labels.db")
    scene = box_scene(0)
    before = box_candidates(scene, 12)
    first = _catalog(store, lambda s: before)
    grasps = first.get(0)
    gone, kept = int(before.ids[9]), int(before.ids[2])  # the new sampler finds only the first 6 again
    first.book.label(gone, "feasible", "ana")
    first.book.label(kept, "infeasible", "ana")
    assert store.stats()["labels_not_sampled"] == 0
    # a new sampler (other parameters: another sampler record) that finds 6 of the 12 and one new grasp
    extra = box_candidates(box_scene(1), 12).subset(np.array([0]))
    extra = replace(extra, scene_id=scene.scene_id, ids=extra.ids ^ 1)
    after = replace(before.subset(np.arange(6)).concat(extra), sampler={"test": "changed"})
    second = _catalog(store, lambda s: after)
    grasps = second.get(0)
    ids = grasps.candidates.ids.tolist()
    assert ids[:7] == after.ids.tolist()  # the new sampling first, ...
    assert sorted(ids[7:]) == sorted(before.ids[6:].tolist())  # ... then what it no longer finds
    state = second.book.state(scene.scene_id)
    assert state.counts()["feasible"] == 1 and state.counts()["infeasible"] == 1
    assert state.codes[ids.index(gone)] != 0 and state.codes[ids.index(kept)] != 0
    stats = store.stats()
    assert stats["labels_not_sampled"] == 1  # the label on the candidate no longer sampled
    assert stats["labelled_candidates"] == 2 and stats["candidates"] == 13
    store.close()


def test_a_reload_with_the_same_sampler_shows_the_same_candidates(tmp_path):
    store = LabelStore.open(tmp_path / "labels.db")
    candidates = box_candidates(box_scene(0), 12)
    one = _catalog(store, lambda s: candidates).get(0).candidates.ids
    two = _catalog(store, lambda s: candidates).get(0).candidates.ids
    assert one.tolist() == two.tolist() == candidates.ids.tolist()
    assert store.stats()["labels_not_sampled"] == 0
    store.close()
