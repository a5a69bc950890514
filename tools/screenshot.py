"""``python -m tools.screenshot [OPTIONS] OUT.png [SERVE ARGS...]``: a screenshot of ``binpick serve`` in headless Chromium.

Starts ``binpick serve SERVE ARGS`` (a temporary database unless ``--db`` is given), waits for the
scene to render, closes the software-WebGL notice and saves the page. Used for
``docs/screenshots/``. OPTIONS (each ``--name=value``, before OUT.png):

- ``--size=WxH``: the page's size in pixels (default 1280x800);
- ``--tab=NAME``: open this tab of the panel first (Label, Picks, Report, ...);
- ``--click=TEXT``: then click the button or check the box named TEXT (repeatable, in order);
- ``--keys=KEYS``: then press these keys one by one over the 3D view (e.g. ``ffxsf``: labels);
- ``--figure=N``: wait for the N-th plotly figure (0: the first; the Report tab's are built in the
  background) and scroll the panel to it;
- ``--zoom-out=N``: mouse-wheel steps over the 3D view (0: the view the app chose);
- ``--pan-px=N``: then drag the view this far to the left with the right button (away from the panel).
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from bench.browser import chromium_page, open_and_render, serve_subprocess


@dataclass
class Shot:
    """What to do on the page before the screenshot (see the module's docstring)."""

    width: int = 1280
    height: int = 800
    tab: str = ""
    clicks: list[str] = field(default_factory=list)
    keys: str = ""
    figure: int | None = None
    zoom_out: int = 0
    pan_px: int = 0


def close_notifications(page) -> None:
    close = page.locator("button.mantine-Notification-closeButton")
    for i in reversed(range(close.count())):
        try:  # the software-WebGL notice; it may be sliding in or out
            close.nth(i).click(timeout=3000, force=True)
        except Exception:
            pass


def click(page, text: str) -> None:
    """Click the button named ``text``, else the checkbox or other control labelled ``text``."""
    button = page.get_by_role("button", name=text, exact=True)
    (button if button.count() else page.get_by_label(text, exact=True)).first.click()


def act(page, shot: Shot) -> None:
    if shot.tab:
        page.get_by_role("tab", name=shot.tab, exact=True).click()
        page.wait_for_timeout(500)
    for text in shot.clicks:
        click(page, text)
        page.wait_for_timeout(1000)
    for key in shot.keys:
        page.keyboard.press(key)
        page.wait_for_timeout(700)
    if shot.figure is not None:
        plot = page.locator(".js-plotly-plot").nth(shot.figure)
        plot.wait_for(timeout=300_000)
        page.wait_for_timeout(1500)  # plotly's first draw
        plot.scroll_into_view_if_needed()
        page.mouse.move(5, 5)  # off the figure: plotly's mode bar hides again
    if shot.zoom_out:
        page.mouse.move(400, 400)
        for _ in range(shot.zoom_out):
            page.mouse.wheel(0, 120)
            page.wait_for_timeout(60)
    if shot.pan_px:
        page.mouse.move(600, 400)
        page.mouse.down(button="right")
        page.mouse.move(600 - shot.pan_px, 400, steps=20)
        page.mouse.up(button="right")


def take(out: Path, serve_args: list[str], settle_ms: int = 4000, shot: Shot | None = None) -> float:
    """Save the screenshot; returns the seconds to the first rendered frame."""
    shot = shot or Shot()
    with tempfile.TemporaryDirectory() as tmp:
        if "--db" not in serve_args:
            serve_args = [*serve_args, "--db", str(Path(tmp) / "screenshot.db")]
        with serve_subprocess(serve_args) as served, chromium_page() as page:
            page.set_viewport_size({"width": shot.width, "height": shot.height})
            run = open_and_render(page, served.url)
            page.wait_for_timeout(settle_ms)
            close_notifications(page)
            act(page, shot)
            page.wait_for_timeout(1500)
            close_notifications(page)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
            return run.first_render_s


def parse(argv: list[str]) -> tuple[Shot, list[str]]:
    """The leading ``--name=value`` options as a :class:`Shot`, and the arguments after them."""
    shot = Shot()
    while argv and argv[0].startswith("--") and "=" in argv[0]:
        key, value = argv[0][2:].split("=", 1)
        if key == "size":
            width, height = value.lower().split("x")
            shot.width, shot.height = int(width), int(height)
        elif key == "tab":
            shot.tab = value
        elif key == "click":
            shot.clicks.append(value)
        elif key == "keys":
            shot.keys = value
        elif key == "figure":
            shot.figure = int(value)
        elif key in ("zoom-out", "pan-px"):
            setattr(shot, key.replace("-", "_"), int(value))
        else:
            break  # a serve option given as --name=value: the rest is serve's
        argv = argv[1:]
    return shot, argv


def main(argv: list[str]) -> int:
    shot, argv = parse(argv)
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    seconds = take(Path(argv[0]), argv[1:], shot=shot)
    print(f"{argv[0]}: first render after {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
