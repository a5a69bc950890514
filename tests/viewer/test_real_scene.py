"""The real Ensenso capture served by the app: its cloud, its candidates and the CNN's predictions."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from annotator.catalog import SceneEntry
from annotator.cnn_scorer import CnnScorer
from annotator.factory import make_catalog
from annotator.labels import LabelBook
from bench.fake_browser import FakeBrowser, wait_for_views
from cli.serve import DEFAULT_GRIPPER
from model.gripper import Gripper
from model.inference import DEFAULT_MODEL
from store.db import LabelStore
from tests.annotator.labelled_db import tiny_checkpoint
from tests.conftest import ENSENSO_ZIP, require_real
from viewer.app import AppConfig, BinpickApp


@pytest.mark.real_data
def test_real_ensenso_bin_with_candidates_and_predictions(tmp_path):
    path = require_real(ENSENSO_ZIP)
    gripper = Gripper.load(DEFAULT_GRIPPER)
    has_default = (DEFAULT_MODEL / "model.json").exists()
    scorer = CnnScorer.load(None if has_default else tiny_checkpoint(tmp_path / "tiny"), gripper)
    store = LabelStore.open(tmp_path / "real.db")
    catalog = make_catalog([SceneEntry(path.name, path=path)], gripper, LabelBook(store), scorer=scorer)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    app = BinpickApp(server, catalog, AppConfig(operator="real"))
    browser = FakeBrowser(server.get_port())
    try:
        view = wait_for_views(app, 1, timeout_s=60)[0]
        g = view.grasps
        assert g is not None
        assert (g.scene.width, g.scene.height) == (1280, 1024)
        cloud = view.client.scene.get_handle_by_name("/bin/cloud")
        assert 50_000 < len(cloud.points) <= 300_000
        assert len(g) >= 50 and view.state.shown == len(g)
        assert g.score_kind == "cnn"
        assert scorer.version is not None
        ids, _scores, _ = store.predictions(scorer.version, scene_id=g.scene_id)
        assert len(ids) == len(g)
        assert view.state.selected is not None and view.gripper.frame.visible
        v = g.detail(view.state.selected, scorer).v[0]
        assert np.isclose(np.linalg.norm(v), gripper.approach_length_m)
    finally:
        browser.close()
        server.stop()
        store.close()
