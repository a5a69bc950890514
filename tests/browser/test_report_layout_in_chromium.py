"""The Report tab in headless Chromium at 1280 x 800 and 1024 x 600, a model beside its parent: in
every plotly figure the title, the subplot titles and the axis titles do not overlap one another
and lie inside the figure (bounding boxes read from the page), and the summary table is not cut."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from bench.browser import CHROMIUM, chromium_page, open_and_render, serve_subprocess
from cli.main import main
from tests.browser.test_keys_in_chromium import close_notifications

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "sample_scenes" / "bracket-00000.tif"  # has ground truth
SIZES = ((1280, 800), (1024, 600))
#: every plotly figure's title boxes: the figure's title, subplot titles (annotations), axis titles
TITLE_BOXES_JS = """() => [...document.querySelectorAll('.js-plotly-plot')].map(plot => {
  const box = r => [r.left, r.top, r.right, r.bottom];
  const titles = [...plot.querySelectorAll('.gtitle, .annotation-text, .g-xtitle text, .g-ytitle text')]
    .filter(e => e.textContent.trim()).map(e => ({text: e.textContent, box: box(e.getBoundingClientRect())}));
  return {figure: box(plot.getBoundingClientRect()), titles};
})"""


def child_of(parent: Path, folder: Path) -> Path:
    """A copy of the ``parent`` checkpoint whose model.json names ``parent`` as what it was retrained from."""
    folder.mkdir(parents=True)
    shutil.copy(parent / "model.safetensors", folder / "model.safetensors")
    meta = json.loads((parent / "model.json").read_text())
    meta.setdefault("training", {})["retrain"] = {**(meta["training"].get("retrain") or {}), "parent": str(parent)}
    (folder / "model.json").write_text(json.dumps(meta))
    return folder


def overlap(a: list[float], b: list[float], slack: float = 0.5) -> bool:
    return a[0] < b[2] - slack and b[0] < a[2] - slack and a[1] < b[3] - slack and b[1] < a[3] - slack


def inside(box: list[float], outer: list[float], slack: float = 1.0) -> bool:
    return (
        box[0] >= outer[0] - slack
        and box[1] >= outer[1] - slack
        and box[2] <= outer[2] + slack
        and box[3] <= outer[3] + slack
    )


def title_problems(figures: list[dict]) -> list[str]:
    """What is wrong with the figures' title boxes: pairs that overlap, titles cut by the figure's edge."""
    problems = []
    for n, fig in enumerate(figures):
        titles = fig["titles"]
        for i, a in enumerate(titles):
            if not inside(a["box"], fig["figure"]):
                problems.append(f"figure {n}: {a['text']!r} {a['box']} outside {fig['figure']}")
            for b in titles[i + 1 :]:
                if overlap(a["box"], b["box"]):
                    problems.append(f"figure {n}: {a['text']!r} {a['box']} overlaps {b['text']!r} {b['box']}")
    return problems


@pytest.mark.browser
@pytest.mark.slow
def test_the_report_tabs_titles_do_not_overlap_at_1280x800_and_1024x600(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    if not SCENE.exists():
        pytest.skip("sample_scenes/ lacks the bracket scene")
    db = tmp_path / "gt.db"
    assert main(["db", "label-from-ground-truth", str(SCENE), "--db", str(db)]) == 0
    model = child_of(ROOT / "models" / "default", tmp_path / "child")
    args = [str(SCENE), "--db", str(db), "--model", str(model), "--operator", "ana", "--max-points", "20000"]
    with serve_subprocess(args) as served, chromium_page() as page:
        open_and_render(page, served.url)
        close_notifications(page)
        page.get_by_role("tab", name="Report").click()
        page.get_by_role("button", name="Build report").click()
        page.locator(".js-plotly-plot").nth(4).wait_for(timeout=300_000)
        page.get_by_text("parent", exact=False).first.wait_for(timeout=60_000)
        for width, height in SIZES:
            page.set_viewport_size({"width": width, "height": height})
            page.wait_for_timeout(2000)  # plotly redraws at the new width
            figures = page.evaluate(TITLE_BOXES_JS)
            assert len(figures) == 5
            assert sum(len(f["titles"]) for f in figures) >= 5 + 2  # the figures' titles and two subplot titles
            assert title_problems(figures) == [], (width, height)
            table = page.locator("table").first  # the summary: model and parent side by side
            cut = table.evaluate("t => t.scrollWidth > t.parentElement.clientWidth + 1")
            assert not cut, (width, height)
