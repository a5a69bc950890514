"""Keys and fields in headless Chromium (``viewer.keyboard``): a name typed in *Operator*, then
Enter and F, labels under that name and types nothing; F on the Picks tab's attempt list just
chosen labels and types nothing (a closed dropdown acts, by the rule)."""

from __future__ import annotations

import re
import time

import pytest

from bench.browser import CHROMIUM, chromium_page, open_and_render, serve_subprocess
from tests.browser.test_picks_in_chromium import collision_log
from tests.browser.test_serve_in_chromium import a_sample_scene, label_events


def wait_for(check, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if check():
            return True
        time.sleep(0.2)
    return bool(check())


def close_notifications(page) -> None:
    close = page.locator("button.mantine-Notification-closeButton")
    for i in range(close.count()):
        try:  # the software-WebGL notice
            close.nth(i).click(timeout=3000, force=True)
        except Exception:
            pass


@pytest.mark.browser
@pytest.mark.slow
def test_a_name_typed_then_enter_and_f_labels_under_that_name(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    db = tmp_path / "labels.db"
    scene = a_sample_scene(tmp_path)
    with serve_subprocess([str(scene), "--db", str(db), "--no-model"]) as served, chromium_page() as page:
        open_and_render(page, served.url)
        close_notifications(page)
        field = page.get_by_label("Operator", exact=True)  # the field has an accessible name
        field.click()
        page.keyboard.type("ana")
        page.keyboard.press("Enter")  # commits the name and gives the keys back
        page.wait_for_timeout(500)
        assert page.evaluate("document.activeElement.tagName") != "INPUT"
        page.keyboard.press("f")
        assert wait_for(lambda: label_events(db) == [("feasible", "ana")]), label_events(db)
        assert field.input_value() == "ana"  # no "f" appended
        status = page.get_by_text(re.compile(r"labelling as"))
        status.first.wait_for(timeout=10_000)
        assert status.first.inner_text().startswith("labelling as ana"), status.first.inner_text()
        field.click()
        page.keyboard.type("x")  # in a text field a hotkey types, never acts
        page.wait_for_timeout(1000)
        assert field.input_value() == "anax"
        assert label_events(db) == [("feasible", "ana")]
        page.keyboard.press("Escape")  # gives the keys back; the typed name is not used
        page.wait_for_timeout(500)
        page.keyboard.press("s")
        assert wait_for(lambda: label_events(db) == [("feasible", "ana"), ("skip", "ana")]), label_events(db)


@pytest.mark.browser
@pytest.mark.slow
def test_f_on_the_picks_attempt_list_labels_and_types_nothing(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    db = tmp_path / "labels.db"
    args = ["--picks", str(collision_log(tmp_path)), "--db", str(db), "--no-model", "--operator", "ana"]
    with serve_subprocess(args) as served, chromium_page() as page:
        open_and_render(page, served.url)
        close_notifications(page)
        page.get_by_role("tab", name="Picks").click()
        dropdowns = page.locator('input[aria-haspopup="listbox"]')
        chooser = next(
            dropdowns.nth(i) for i in range(dropdowns.count()) if (dropdowns.nth(i).input_value() or "").startswith("#")
        )
        chooser.click()
        page.get_by_role("option", name=re.compile(r"^#2 ")).click()
        page.get_by_text("pick #2", exact=False).first.wait_for(timeout=60_000)
        chosen = chooser.input_value()
        assert chosen.startswith("#2 ")
        page.keyboard.press("f")  # the list is closed: the hotkey acts, nothing is typed
        assert wait_for(lambda: label_events(db) == [("feasible", "ana")]), label_events(db)
        assert chooser.input_value() == chosen


@pytest.mark.browser
@pytest.mark.slow
def test_two_operators_each_type_a_name_and_label_under_it(tmp_path):
    from playwright.sync_api import sync_playwright

    from bench.browser import CHROMIUM_ARGS, VIEWPORT

    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    db = tmp_path / "labels.db"
    scene = a_sample_scene(tmp_path)
    with serve_subprocess([str(scene), "--db", str(db), "--no-model"]) as served, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            pages = [browser.new_context(viewport=VIEWPORT).new_page() for _ in range(2)]  # own localStorage each
            for page in pages:
                open_and_render(page, served.url)
                close_notifications(page)
            for page, name in zip(pages, ("ana", "ben"), strict=True):
                page.get_by_label("Operator", exact=True).click()
                page.keyboard.type(name)
                page.keyboard.press("Enter")
            for page in pages:
                page.wait_for_timeout(500)
                page.keyboard.press("f")
                page.keyboard.press("x")
            expected = {("feasible", "ana"), ("infeasible", "ana"), ("feasible", "ben"), ("infeasible", "ben")}
            assert wait_for(lambda: set(label_events(db)) == expected and len(label_events(db)) == 4), label_events(db)
            assert [p.get_by_label("Operator", exact=True).input_value() for p in pages] == ["ana", "ben"]
        finally:
            browser.close()
