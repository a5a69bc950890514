"""A database labelled from ground truth in headless Chromium: the Label and Scenes tabs show the
counts of ``db stats``, the finished first scene says so and N opens the next scene with work."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.browser import CHROMIUM, chromium_page, open_and_render, serve_subprocess
from cli.main import main
from store.db import LabelStore
from tests.browser.test_keys_in_chromium import close_notifications

ROOT = Path(__file__).resolve().parents[2]
LABELLED = ROOT / "sample_scenes" / "bracket-00000.tif"  # has ground truth
UNLABELLED = ROOT / "sample_scenes" / "bracket-00000_top.tif"  # has none: the scene with work


@pytest.mark.browser
@pytest.mark.slow
def test_counts_of_a_ground_truth_database_and_the_finished_scene_in_the_browser(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    if not (LABELLED.exists() and UNLABELLED.exists()):
        pytest.skip("sample_scenes/ lacks the bracket scenes")
    db = tmp_path / "gt.db"
    assert main(["db", "label-from-ground-truth", str(LABELLED), "--db", str(db)]) == 0
    with LabelStore.open(db) as store:
        stats = store.stats()
    labelled = stats["labelled_candidates"]
    assert labelled > 0 and stats["candidates"] == labelled
    args = [str(LABELLED), str(UNLABELLED), "--db", str(db), "--no-model", "--operator", "ana"]
    with serve_subprocess(args) as served, chromium_page() as page:
        open_and_render(page, served.url)
        close_notifications(page)
        page.get_by_text("Scene finished", exact=False).first.wait_for(timeout=30_000)
        assert page.get_by_text(f"{labelled:,} / 24,000", exact=False).count() >= 1  # the Label tab's total
        assert page.get_by_role("button", name="Next scene with work (N)").is_visible()
        page.get_by_role("tab", name="Scenes").click()
        table = page.locator("table").first
        table.wait_for(timeout=10_000)
        rows = page.locator("tr").all_inner_texts()
        assert any(f"{labelled} / {labelled}" in r for r in rows), rows  # the open scene, from the database
        assert any("not sampled yet" in r for r in rows), rows  # the other scene, never "?"
        assert any("ground-truth" in r and f"{stats['labelled_by_operator']['ground-truth']}" in r for r in rows), rows
        page.keyboard.press("n")  # the next scene with work
        scene = page.get_by_label("Scene", exact=True)
        page.wait_for_function("el => el.value.startsWith('2.')", arg=scene.element_handle(), timeout=60_000)
        page.get_by_role("tab", name="Label").click()
        page.get_by_text("queue 1/", exact=False).first.wait_for(timeout=30_000)
        assert page.get_by_text("Scene finished", exact=False).count() == 0
