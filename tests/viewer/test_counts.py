"""One definition of every count: the app's Scenes tab and `binpick db stats` agree (README, *Counts*)."""

from __future__ import annotations

from pathlib import Path

import pytest

from annotator.progress import progress_summary

SAMPLE_SCENES = Path(__file__).resolve().parents[2] / "sample_scenes"


def test_the_app_and_db_stats_count_alike(served):
    a, b = served.connect("ana"), served.connect("ben")
    a.label("feasible")
    a.label("skip")
    a.label("infeasible")
    a.undo()  # an undone label counts nowhere
    b.label("infeasible")
    b.label("skip")
    head = int(a.session.queue[0])
    b.select(head)
    b.label("infeasible")  # disputed: labelled once, a label of each operator
    p = progress_summary(served.app.catalog, served.app.book, 100)
    stats = served.store.stats(target=100)
    assert p.total_labelled == stats["progress"]["labelled"] == stats["labelled_candidates"] == 2
    assert p.operators == stats["labelled_by_operator"] == {"ana": 1, "ben": 2}
    assert p.skips == stats["skipped_by_operator"] == {"ana": 1, "ben": 1}
    a.refresh_labels()
    assert "| ben | 2 | 1 |" in a.gui.operators_table.content and "| ana | 1 | 1 |" in a.gui.operators_table.content


def test_scenes_not_opened_are_counted_from_the_database(tmp_path):
    """Scenes in the database that the app has not opened: their counts come from the store (as
    ``db stats`` counts them), never "?"; a scene not in the database says it is not sampled yet."""
    import numpy as np

    from annotator.catalog import SceneCatalog, SceneEntry
    from annotator.labels import LabelBook
    from annotator.progress import StoredCounts
    from tests.annotator.labelled_db import labelled_db
    from tests.annotator.synthetic import GRIPPER, box_candidates
    from viewer.markup import scenes_table

    db = labelled_db(tmp_path / "db", scenes=2)
    ids = db.candidates[1].ids
    db.store.append_labels(ids[:3], np.array(["skip", "skip", "feasible"]), "ben", source="human")
    entries = [SceneEntry(p.name, path=p) for p in db.scene_paths] + [SceneEntry("new", path=tmp_path / "new.png")]
    catalog = SceneCatalog(entries, lambda path: None, box_candidates, None, GRIPPER, LabelBook(db.store))  # type: ignore[arg-type]
    stored = StoredCounts.read(catalog.book)
    p = progress_summary(catalog, catalog.book, 100, stored=stored)
    stats = db.store.stats(target=100)
    assert p.total_labelled == stats["labelled_candidates"] == 24
    assert p.operators == stats["labelled_by_operator"] == {"ana": 24, "ben": 1}
    assert p.skips == stats["skipped_by_operator"] == {"ben": 2}
    assert [(s.labelled, s.candidates, s.done) for s in p.scenes] == [(12, 12, 12), (12, 12, 12), (0, None, 0)]
    table = scenes_table(p)
    assert "?" not in table and "12 / 12" in table and "not sampled yet" in table


def _stats_of_served(app) -> dict:
    """What the app's panels show, as numbers: the Label tab's total, the Scenes tab's rows and
    operators table (read back from the GUI's markdown)."""
    import re

    view = next(iter(app.clients.values()))
    view.gui.update_panel()
    total = re.search(r"\*\*([\d,]+) / ([\d,]+)\*\*", view.gui.summary.content)
    assert total is not None, view.gui.summary.content
    rows = re.findall(r"\| ▶? \| (.+?) \| (.+?) \|", view.gui.scene_table.content)
    operators = dict(re.findall(r"\| ((?:\\.|\w)+) \| (\d+) \| \d+ \|", view.gui.operators_table.content))
    return {
        "labelled": int(total.group(1).replace(",", "")),
        "scenes": {k.replace("\\", ""): v for k, v in rows},
        "operators": {k.replace("\\", ""): int(v) for k, v in operators.items()},  # names unescaped
    }


@pytest.mark.slow
def test_every_panel_counts_a_ground_truth_database_as_db_stats_does(tmp_path):
    """A database labelled from ground truth (its scenes never opened in the app): the Label tab's
    total, every scene's row of the Scenes tab (no "?") and the operators equal ``db stats``."""
    import sqlite3

    import tyro
    import viser

    from annotator.factory import make_catalog, make_reader, make_scorer
    from annotator.labels import LabelBook
    from bench.fake_browser import FakeBrowser, wait_for_views
    from cli.main import main
    from cli.serve import ServeArgs, check_flags
    from store.db import LabelStore
    from store.read import find_scenes
    from viewer.app import BinpickApp

    scenes = [p for p in find_scenes(SAMPLE_SCENES) if p.with_suffix(".gt.json").exists()]
    if len(scenes) < 2:
        pytest.skip("sample_scenes/ has fewer than two scenes with ground truth")
    db = tmp_path / "gt.db"
    assert main(["db", "label-from-ground-truth", str(SAMPLE_SCENES), "--db", str(db)]) == 0
    with sqlite3.connect(db) as conn:
        per_scene = dict(
            conn.execute(
                "SELECT s.path, count(*) FROM candidate_labels l JOIN candidates c ON c.id = l.candidate_id"
                " JOIN scenes s ON s.scene_id = c.scene_id WHERE l.label != 'skip' GROUP BY s.path"
            ).fetchall()
        )
        sizes = dict(
            conn.execute(
                "SELECT s.path, count(*) FROM candidates c JOIN scenes s ON s.scene_id = c.scene_id GROUP BY s.path"
            ).fetchall()
        )
    checked = check_flags(tyro.cli(ServeArgs, args=[*map(str, scenes), "--db", str(db), "--port", "0"]))
    store = LabelStore.open(db)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    catalog = make_catalog(
        checked.entries,
        checked.gripper,
        LabelBook(store),
        reader=make_reader(checked.options),
        sampler=checked.sampling.sampler(checked.gripper),
        scorer=make_scorer(checked.gripper, use_model=False),
    )
    app = BinpickApp(server, catalog, checked.config)
    browser = FakeBrowser(server.get_port())
    try:
        wait_for_views(app, 1, timeout_s=120)
        stats = store.stats()
        shown = _stats_of_served(app)
        assert shown["labelled"] == stats["labelled_candidates"] == stats["progress"]["labelled"]
        assert shown["operators"] == stats["labelled_by_operator"]
        expected = {}
        for entry in catalog.entries:
            assert entry.path is not None
            path = str(entry.path.resolve())
            expected[entry.name] = f"{per_scene[path]} / {sizes[path]}"
        assert shown["scenes"] == expected  # every scene, opened or not
    finally:
        browser.close()
        app.close()
        server.stop()
        store.close()
