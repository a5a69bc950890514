"""``binpick report --html``: one self-contained file (plotly inline, crops as data URIs), the
parent beside the model, opened in headless Chromium with no network; and a planted mislabelled
stratum from ``db label-from-ground-truth`` tops the likely label errors."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import cli.report
import cli.retrain
from cli.main import main
from tests.annotator.labelled_db import labelled_db, tiny_checkpoint

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "var" / "screenshots"
CHROMIUM = Path("/usr/bin/chromium")
REMOTE_SCRIPT = re.compile(r"<script[^>]*\bsrc\s*=\s*[\"']?(https?:)?//", re.IGNORECASE)


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> dict:
    """A retrained child of a tiny parent and its HTML report on the child's held-out scene."""
    folder = tmp_path_factory.mktemp("html")
    db = labelled_db(folder / "db", scenes=4)
    db.store.close()
    parent = tiny_checkpoint(folder / "parent")
    argv = ["--db", str(db.path), "--parent", str(parent), "--out", str(folder / "m1"), "--epochs", "1", "--quiet"]
    child = cli.retrain.run(cli.retrain.tyro.cli(cli.retrain.RetrainArgs, args=argv))
    out = folder / "reports" / "m1.html"
    argv = ["--db", str(db.path), "--model", child["checkpoint"], "--html", str(out), "--json"]
    report = cli.report.run(cli.report.tyro.cli(cli.report.ReportArgs, args=argv))
    return {"db": db.path, "child": child, "html": out, "report": report, "text": out.read_text()}


def test_html_is_one_file_with_no_remote_script(page):
    assert page["report"]["html"] == str(page["html"]) and page["html"].is_file()
    text = page["text"]
    assert not REMOTE_SCRIPT.search(text)
    markup = re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.DOTALL)  # the page outside the scripts
    assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:)?//", markup) and "<link" not in markup
    assert text.count("<script") >= 6  # plotly itself and one per figure, inline
    assert "Plotly.newPlot" in text


def test_html_shows_the_figures_model_and_parent(page):
    text = page["text"]
    for div in ("fig-pr", "fig-roc", "fig-reliability", "fig-confusion", "fig-strata"):
        assert f'id="{div}"' in text
    assert page["child"]["version"] in text and page["child"]["parent_version"] in text
    assert "ECE" in text and "judged on the same candidates" in text


def test_html_lists_worst_cases_with_crop_thumbnails(page):
    text = re.sub(r"<script[^>]*>.*?</script>", "", page["text"], flags=re.DOTALL)
    confusion = page["report"]["confusion"]
    shown = min(12, confusion["false_positive"]) + min(12, confusion["false_negative"])
    shown += min(12, page["report"]["label_errors"]["count"])
    assert text.count('<img alt="crop of ') == shown
    assert text.count('src="data:image/png;base64,') == shown
    for cid in page["report"]["errors"]["false_positives"][:3]:
        assert f'data-candidate="{cid}"' in text


def test_html_names_each_cases_scene_and_the_go_to_text_that_opens_it_in_the_app(page):
    from store.db import LabelStore
    from viewer.navigation import parse_go_to

    text = re.sub(r"<script[^>]*>.*?</script>", "", page["text"], flags=re.DOTALL)
    with LabelStore.open(page["db"]) as store:
        names = {s.scene_id: s.path.name for s in store.scenes()}
    cases = re.findall(r'<figure class="case [a-z_]+" data-candidate="([0-9a-f]{16})">(.*?)</figure>', text, re.DOTALL)
    assert cases
    for cid, body in cases:
        assert f'Go to: <code class="go-to" title="paste into Go to in the app">{cid}</code>' in body
        assert parse_go_to(cid).candidate_id is not None  # the app's Go to field takes it as it is
        scene = re.search(r"scene ([^,]+),", body)
        assert scene is not None and scene.group(1) in names.values(), body
    assert "Go to</em> field" in text


def test_label_errors_by_cause_are_ranked_by_their_share(page):
    by_cause = page["report"]["label_errors"]["by_cause"]
    assert set(by_cause) == {
        "missing_depth",
        "near_border",
        "touching_neighbours",
        "tilted_surface",
        "width_near_limit",
    }
    shares = [g["share"] or 0.0 for g in by_cause.values()]
    assert shares == sorted(shares, reverse=True)
    for g in by_cause.values():
        assert g["label_errors"] <= g["candidates"] <= page["report"]["counts"]["candidates"]


@pytest.mark.parametrize("name", ["report.txt", "folder"])
def test_bad_html_path_is_one_line_exit_2(page, tmp_path, capsys, name):
    out = tmp_path / name
    if name == "folder":
        out.mkdir()
    capsys.readouterr()
    assert main(["report", "--db", str(page["db"]), "--model", page["child"]["checkpoint"], "--html", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--html" in err and "\n" not in err
    assert not (tmp_path / "report.txt").exists()


@pytest.mark.browser
@pytest.mark.slow
def test_html_opens_offline_in_chromium_and_shows_the_plots(page):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    from playwright.sync_api import sync_playwright

    args = ["--no-sandbox", "--headless=new", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
            "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
    requests: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=args)
        try:
            context = browser.new_context(offline=True, viewport={"width": 1280, "height": 1600})
            tab = context.new_page()
            tab.on("request", lambda r: requests.append(r.url))
            tab.goto(page["html"].as_uri())
            tab.wait_for_selector("#fig-strata .main-svg", timeout=120_000)
            plots = tab.locator(".js-plotly-plot").count()
            curves = tab.locator("#fig-pr .scatterlayer .trace").count()
            loaded = tab.evaluate("[...document.images].every(i => i.complete && i.naturalWidth > 0)")
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            tab.screenshot(path=str(SCREENSHOTS / "report_html.png"))
        finally:
            browser.close()
    assert plots == 5 and curves == 2  # model and parent
    assert loaded
    assert all(u.startswith(("file:", "data:")) for u in requests), requests


SAMPLES = ROOT / "sample_scenes"


def planted(db: Path, rate: str) -> dict:
    argv = ["db", "label-from-ground-truth", str(SAMPLES), "--db", str(db), "--json", "--seed", "1"]
    assert main([*argv, "--flip-rate", rate, "--flip-where", "near_border"] if rate != "0" else argv) == 0
    report_argv = ["--db", str(db), "--model", str(ROOT / "models" / "default"), "--source", "synthetic"]
    return cli.report.run(cli.report.tyro.cli(cli.report.ReportArgs, args=[*report_argv, "--json"]))


@pytest.mark.slow
def test_a_planted_mislabelled_stratum_tops_the_likely_label_errors(tmp_path, capsys):
    flipped = planted(tmp_path / "flipped.db", "0.8")["label_errors"]["by_cause"]
    clean = planted(tmp_path / "clean.db", "0")["label_errors"]["by_cause"]
    capsys.readouterr()
    assert next(iter(flipped)) == "near_border"
    assert flipped["near_border"]["share"] > flipped["near_border"]["share_without"]
    assert next(iter(clean)) != "near_border"  # without the plant, another stratum leads
    assert flipped["near_border"]["share"] > 5 * clean["near_border"]["share"]
