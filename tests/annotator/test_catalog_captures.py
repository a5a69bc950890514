"""Each capture of a multi-capture file camera is its own catalog entry, read with its capture."""

from __future__ import annotations

from pathlib import Path

from annotator.catalog import SceneCatalog, SceneEntry
from annotator.grasps import SamplerQualityScorer
from annotator.labels import LabelBook
from store.db import LabelStore
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene


def test_the_reader_gets_the_capture_of_the_entry():
    calls = []

    def reader(path, capture=None):
        calls.append((path.name, capture))
        return box_scene(len(calls))

    entries = [SceneEntry("cell.zip [a]", Path("cell.zip"), capture="a"), SceneEntry("one.tiff", Path("one.tiff"))]
    with LabelStore.open(":memory:") as store:
        catalog = SceneCatalog(
            entries, reader, box_candidates, SamplerQualityScorer(GRIPPER), GRIPPER, LabelBook(store)
        )
        catalog.get(0)
        catalog.get(1)
    assert calls == [("cell.zip", "a"), ("one.tiff", None)]
