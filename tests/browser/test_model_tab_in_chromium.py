"""The Model and Report tabs in headless Chromium: on the sample scenes labelled from ground truth,
a retrain started with the page's button finishes, and the report shows its PR curve."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bench.browser import CHROMIUM, chromium_page, open_and_render, serve_subprocess

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "var" / "screenshots"


def label_from_ground_truth(db: Path) -> dict:
    """``binpick db label-from-ground-truth sample_scenes --db DB --json`` (about half a minute)."""
    cmd = [
        sys.executable,
        "-m",
        "cli.main",
        "db",
        "label-from-ground-truth",
        "sample_scenes",
        "--db",
        str(db),
        "--json",
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, check=True)
    return json.loads(done.stdout)


def click_tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


@pytest.mark.browser
@pytest.mark.slow
def test_retrain_from_the_page_then_the_report_shows_the_pr_curve(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    db = tmp_path / "gt.db"
    labelled = label_from_ground_truth(db)
    assert len(labelled["scenes"]) == 4
    args = ["sample_scenes", "--db", str(db), "--operator", "browser-op", "--max-points", "20000"]
    with serve_subprocess(args) as served, chromium_page() as page:
        open_and_render(page, served.url)
        click_tab(page, "Model")
        epochs = page.get_by_label("Epochs")
        epochs.fill("2")
        epochs.press("Enter")
        page.get_by_role("button", name="Retrain", exact=True).click()
        page.get_by_text("Retrain: finished", exact=False).wait_for(timeout=300_000)
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SCREENSHOTS / "model_tab.png"))
        page.get_by_role("button", name="Switch to the new model").click()
        page.get_by_role("button", name="Switch back to", exact=False).wait_for(timeout=180_000)
        click_tab(page, "Report")
        page.get_by_role("button", name="Build report").click()
        page.locator(".js-plotly-plot").first.wait_for(timeout=180_000)
        page.get_by_text("Precision-recall").first.wait_for(timeout=60_000)
        close = page.locator(".mantine-Notification-closeButton")
        while close.count():  # the notifications (software WebGL, model switched) out of the way
            close.first.click()
            page.wait_for_timeout(300)
        page.locator(".js-plotly-plot").first.scroll_into_view_if_needed()
        page.wait_for_timeout(1500)  # plotly's first draw
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        shot = page.screenshot(path=str(SCREENSHOTS / "report_tab.png"))
        assert len(shot) > 10_000
        assert page.locator(".js-plotly-plot").count() >= 5
        assert page.get_by_text("parent default-", exact=False).count() > 0  # the parent beside the model
