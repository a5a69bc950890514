"""``binpick serve`` in headless Chromium: the page connects, the scene renders, F reaches the database."""

from __future__ import annotations

import sqlite3
import time
from collections import Counter
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from bench.browser import CHROMIUM, CHROMIUM_ARGS, canvas_variance, chromium_page, open_and_render, serve_subprocess
from bench.browser_latency import key_to_next
from store.read import find_scenes

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "var" / "screenshots"


def a_sample_scene(tmp_path: Path) -> Path:
    """The first scene of sample_scenes/; a synthetic box written as a point-map TIFF if there is none."""
    found = find_scenes(ROOT / "sample_scenes")
    if found:
        return found[0]
    from store.write import write_point_map_tiff
    from tests.annotator.synthetic import box_scene

    path = tmp_path / "box.tiff"
    write_point_map_tiff(path, box_scene(0, 640, 512))
    return path


def label_events(db: Path) -> list[tuple[str, str]]:
    """(label, operator) of every label event a person wrote (not the robot's pick outcomes)."""
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT label, operator FROM label_events WHERE source = 'human' ORDER BY id").fetchall()


@pytest.mark.browser
@pytest.mark.slow
def test_press_f_in_the_browser_labels_in_the_database(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    db = tmp_path / "labels.db"
    scene = a_sample_scene(tmp_path)
    with serve_subprocess([str(scene), "--db", str(db), "--operator", "browser-op"]) as served, chromium_page() as page:
        run = open_and_render(page, served.url)
        assert any("Connected" in line for line in run.console)
        assert canvas_variance(run.screenshot) > 60.0  # the 3D view is not blank
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        (SCREENSHOTS / "browser_test.png").write_bytes(run.screenshot)
        assert label_events(db) == []
        page.keyboard.press("f")
        deadline = time.monotonic() + 30
        while not label_events(db) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert label_events(db) == [("feasible", "browser-op")]


@pytest.mark.browser
@pytest.mark.slow
def test_two_operators_label_40_candidates_each_and_none_twice(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    db = tmp_path / "labels.db"
    scene = a_sample_scene(tmp_path)
    with serve_subprocess([str(scene), "--db", str(db), "--no-model"]) as served, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            run = key_to_next(browser, served.url, ["ana", "ben"], presses=40)
        finally:
            browser.close()
    events = label_events(db)
    assert Counter(op for _, op in events) == {"ana": 40, "ben": 40}
    with sqlite3.connect(db) as conn:
        twice = conn.execute(
            "SELECT count(*) FROM (SELECT candidate_id FROM label_events GROUP BY candidate_id HAVING count(*) > 1)"
        ).fetchone()[0]
    assert twice == 0
    assert not set(run.ids["ana"]) & set(run.ids["ben"])  # never shown the same candidate
    assert len(run.latencies_ms) >= 70  # measured (reported by binpick bench, not asserted)
    assert len(run.latencies_3d_ms) >= 70  # key -> the 3D selection drawn, measured in the page
    assert len(run.next_frame_ms) >= 70 and min(run.next_frame_ms) > 0
    print(f"key -> next candidate: median {run.median_ms} ms, p90 {run.p90_ms} ms (two operators)")
