"""A real ViserServer on a free port serving two in-memory box scenes, and fake browsers for it."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import viser

from annotator.catalog import SceneEntry
from annotator.factory import make_catalog, make_scorer
from annotator.grasps import Sampler, Scorer
from annotator.hotkeys import Hotkeys
from annotator.labels import LabelBook
from bench.fake_browser import FakeBrowser, wait_for_views
from store.db import LabelStore
from store.read import read_scene
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene
from viewer.app import AppConfig, BinpickApp, ClientView


@dataclass
class Served:
    server: viser.ViserServer
    app: BinpickApp
    store: LabelStore
    db_path: Path
    browsers: list[FakeBrowser] = field(default_factory=list)

    def connect(self, operator: str | None = None) -> ClientView:
        """Open one more fake browser tab; returns its view once its first candidate is selected."""
        before = set(self.app.clients)
        self.browsers.append(FakeBrowser(self.server.get_port()))
        views = wait_for_views(self.app, len(before) + 1)
        view = next(v for v in views if v.client.client_id not in before)
        if operator:
            view.set_operator(operator)
        return view


def serve(
    tmp_path: Path,
    hotkeys: Hotkeys | None = None,
    scenes: int = 2,
    scorer: Scorer | None = None,
    sampler: Sampler = box_candidates,
    extra_entries: tuple[SceneEntry, ...] = (),
) -> Served:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    db_path = tmp_path / "labels.db"
    store = LabelStore.open(db_path)
    book = LabelBook(store)
    entries = [SceneEntry(f"box-{i}", scene=box_scene(i)) for i in range(scenes)] + list(extra_entries)
    catalog = make_catalog(
        entries,
        GRIPPER,
        book,
        reader=read_scene,
        sampler=sampler,
        scorer=scorer or make_scorer(GRIPPER, use_model=False),
    )
    app = BinpickApp(server, catalog, AppConfig(operator="ana", hotkeys=hotkeys or Hotkeys()))
    return Served(server, app, store, db_path)


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    s = serve(tmp_path)
    yield s
    s.app.close()
    for b in s.browsers:
        b.close()
    s.server.stop()
    s.store.close()


@pytest.fixture
def make_served(tmp_path: Path) -> Iterator:
    """serve() with options; everything it started is stopped afterwards."""
    started: list[Served] = []

    def make(**kwargs) -> Served:
        folder = tmp_path / f"s{len(started)}"
        folder.mkdir()
        started.append(serve(folder, **kwargs))
        return started[-1]

    yield make
    for s in started:
        s.app.close()
        for b in s.browsers:
            b.close()
        s.server.stop()
        s.store.close()
