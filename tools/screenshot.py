"""``python -m tools.screenshot [--zoom-out=N] [--pan-px=N] OUT.png [SERVE ARGS...]``: a screenshot of ``binpick serve`` in headless Chromium.

Starts ``binpick serve SERVE ARGS`` (a temporary database unless ``--db`` is given), waits for the
scene to render, closes the software-WebGL notice and saves the page. Used for
``docs/screenshots/``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from bench.browser import chromium_page, open_and_render, serve_subprocess


def take(out: Path, serve_args: list[str], settle_ms: int = 4000, zoom_out: int = 0, pan_px: int = 0) -> float:
    """Save the screenshot; returns the seconds to the first rendered frame.

    zoom_out: mouse-wheel steps over the 3D view before the shot (0: the view the app chose);
    pan_px: then drag the view this far to the left with the right button (away from the panel).
    """
    with tempfile.TemporaryDirectory() as tmp:
        if "--db" not in serve_args:
            serve_args = [*serve_args, "--db", str(Path(tmp) / "screenshot.db")]
        with serve_subprocess(serve_args) as served, chromium_page() as page:
            run = open_and_render(page, served.url)
            page.wait_for_timeout(settle_ms)
            close = page.locator("button.mantine-Notification-closeButton")
            for i in range(close.count()):
                try:  # the software-WebGL notice; it may be sliding in or out
                    close.nth(i).click(timeout=3000, force=True)
                except Exception:
                    pass
            if zoom_out:
                page.mouse.move(400, 400)
                for _ in range(zoom_out):
                    page.mouse.wheel(0, 120)
                    page.wait_for_timeout(60)
            if pan_px:
                page.mouse.move(600, 400)
                page.mouse.down(button="right")
                page.mouse.move(600 - pan_px, 400, steps=20)
                page.mouse.up(button="right")
            page.wait_for_timeout(1500)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
            return run.first_render_s


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    options = {"--zoom-out": 0, "--pan-px": 0}
    while argv and argv[0].split("=", 1)[0] in options:
        key, value = argv[0].split("=", 1)
        options[key], argv = int(value), argv[1:]
    seconds = take(Path(argv[0]), argv[1:], zoom_out=options["--zoom-out"], pan_px=options["--pan-px"])
    print(f"{argv[0]}: first render after {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
