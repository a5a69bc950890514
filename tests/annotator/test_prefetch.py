"""The next candidates' details and hints are computed before the key press that shows them: in one
model batch, once (a key press waits for a prefetch of the same candidate instead of repeating it)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from annotator.catalog import SceneCatalog, SceneEntry
from annotator.grasps import GraspDetails, SamplerQualityScorer, build_scene_grasps
from annotator.labels import LabelBook
from annotator.prefetch import Prefetcher
from annotator.session import LabellingSession
from store.db import LabelStore
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene


class CountingScorer(SamplerQualityScorer):
    """The sampler's quality, counting the candidates each ``details`` call was asked for."""

    def __init__(self, release: threading.Event | None = None) -> None:
        super().__init__(GRIPPER)
        self.calls: list[int] = []
        self.release = release

    def details(self, scene, candidates) -> GraspDetails:
        self.calls.append(len(candidates))
        if self.release is not None:
            self.release.wait(10.0)
        return super().details(scene, candidates)


def _grasps(scorer):
    scene = box_scene(0)
    return build_scene_grasps(scene, box_candidates(scene), scorer, GRIPPER)


def test_prepare_details_in_one_batch_equal_those_computed_one_by_one():
    batched, single = CountingScorer(), CountingScorer()
    g, h = _grasps(batched), _grasps(single)
    g.prepare([3, 1, 2, 1], batched)
    assert batched.calls == [3] and all(g.is_prepared(i) for i in (1, 2, 3))
    for i in (1, 2, 3):
        a, b = g.detail(i, batched), h.detail(i, single)
        assert (
            a.crops is not None and b.crops is not None and a.image_to_crop is not None and b.image_to_crop is not None
        )
        np.testing.assert_array_equal(a.crops, b.crops)
        np.testing.assert_array_equal(a.image_to_crop, b.image_to_crop)
        assert g.hints(i, batched) == h.hints(i, single)
    assert batched.calls == [3]  # the key press found them cached


def test_a_key_press_waits_for_the_prefetch_of_its_candidate_instead_of_repeating_it():
    release = threading.Event()
    scorer = CountingScorer(release)
    g = _grasps(scorer)
    background = threading.Thread(target=g.prepare, args=([4, 5], scorer))
    background.start()
    while not scorer.calls:  # the prefetch is inside the model
        time.sleep(0.001)
    shown: list = []
    foreground = threading.Thread(target=lambda: shown.append(g.hints(4, scorer)))
    foreground.start()
    release.set()
    background.join()
    foreground.join()
    assert scorer.calls == [2] and shown == [g.hints(4, scorer)]


@pytest.fixture
def session():
    store = LabelStore.open(":memory:")
    catalog = SceneCatalog(
        [SceneEntry("box", scene=box_scene(0))],
        None,
        box_candidates,
        SamplerQualityScorer(GRIPPER),
        GRIPPER,
        LabelBook(store),
    )
    s = LabellingSession(catalog.book, catalog.scorer, "ana")
    s.open_scene(catalog.get(0))
    yield s
    store.close()


def test_upcoming_lists_what_the_next_labels_will_select(session):
    upcoming = session.upcoming(3)
    assert session.selected is not None and session.selected not in upcoming
    served = []
    for _ in range(3):
        session.label("feasible")
        served.append(session.selected)
    assert served == upcoming.tolist()
    assert session.upcoming(0).size == 0


def test_the_prefetcher_prepares_the_upcoming_candidates(session):
    prefetcher = Prefetcher()
    try:
        g = session.grasps
        upcoming = session.upcoming(3)
        prefetcher.request(g, upcoming, session.scorer)
        deadline = time.monotonic() + 20.0
        while not all(g.is_prepared(int(i)) for i in upcoming) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert all(g.is_prepared(int(i)) for i in upcoming) and prefetcher.computed == 3
        prefetcher.request(g, upcoming, session.scorer)  # prepared already: nothing to do
        assert prefetcher.idle()
    finally:
        prefetcher.close()
