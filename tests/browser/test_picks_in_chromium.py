"""The Picks tab in headless Chromium: a failed pick with a collision shows red points next to the gripper."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from bench.browser import CHROMIUM, chromium_page, open_and_render, serve_subprocess

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "var" / "screenshots"
SAMPLE_LOG = ROOT / "sample_scenes" / "picks.jsonl"
#: half the side of the square around the view's centre (where the view turned to the grasp), pixels
NEAR_PX = 220


def collision_log(tmp_path: Path) -> Path:
    """The sample log's collisions (the first of them is opened first, the test selects the second)."""
    lines = [json.loads(x) for x in SAMPLE_LOG.read_text().splitlines()]
    chosen = [x for x in lines if x.get("failure_cause") == "collision"][:2]
    for x in chosen:
        x["scene"] = str(SAMPLE_LOG.parent / x["scene"])
    log = tmp_path / "collisions.jsonl"
    log.write_text("".join(json.dumps(x) + "\n" for x in chosen))
    return log


def red_near_centre(png: bytes) -> int:
    """Pixels that are clearly red (also under the see-through gripper) in the square of side
    2 NEAR_PX around the middle of the 3D view."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(np.int32)
    h, w = img.shape[:2]
    window = img[h // 2 - NEAR_PX : h // 2 + NEAR_PX, w // 2 - NEAR_PX : w // 2 + NEAR_PX]
    b, g, r = window[..., 0], window[..., 1], window[..., 2]
    return int(((r > 120) & (r * 10 > g * 16) & (r * 10 > b * 16)).sum())


@pytest.mark.browser
@pytest.mark.slow
def test_a_failed_pick_with_a_collision_shows_red_points_next_to_the_gripper(tmp_path):
    assert CHROMIUM.exists(), f"{CHROMIUM} missing: apt-get install -y chromium"
    log = collision_log(tmp_path)
    args = ["--picks", str(log), "--db", str(tmp_path / "labels.db"), "--no-model"]
    with serve_subprocess(args) as served, chromium_page() as page:
        open_and_render(page, served.url)
        close = page.locator("button.mantine-Notification-closeButton")
        for i in range(close.count()):
            try:  # the software-WebGL notice
                close.nth(i).click(timeout=3000, force=True)
            except Exception:
                pass
        page.get_by_role("tab", name="Picks").click()
        dropdowns = page.locator('input[aria-haspopup="listbox"]')  # the Attempt list shows "#1 ✗ collision ..."
        chooser = next(
            dropdowns.nth(i) for i in range(dropdowns.count()) if (dropdowns.nth(i).input_value() or "").startswith("#")
        )
        chooser.click()
        page.get_by_role("option", name=re.compile(r"^#2 ✗ collision")).click()
        page.get_by_text("pick #2", exact=False).first.wait_for(timeout=60_000)
        page.wait_for_timeout(5000)  # the scene switch streams in, the view turns to the grasp
        with_points = page.screenshot()
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        (SCREENSHOTS / "pick_collision.png").write_bytes(with_points)
        boxes = page.locator('input[type="checkbox"]')
        toggle = next(
            boxes.nth(i) for i in range(boxes.count()) if boxes.nth(i).is_visible() and boxes.nth(i).is_checked()
        )
        toggle.click()  # "Swept points (red)" off: what stays red is not the highlight
        page.wait_for_timeout(3000)
        without = page.screenshot()
    red, red_without = red_near_centre(with_points), red_near_centre(without)
    print(f"red pixels near the gripper: {red} with the swept points, {red_without} without")
    assert red >= 100
    assert red > 4 * red_without
