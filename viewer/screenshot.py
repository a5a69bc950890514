"""``python -m viewer.screenshot OUT.png [SERVE ARGS...]``: a screenshot of ``binpick serve`` in headless Chromium.

Starts ``binpick serve SERVE ARGS`` (a temporary database unless ``--db`` is given), waits for the
scene to render, closes the software-WebGL notice and saves the page. Used for
``docs/screenshots/``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from viewer.browser_check import chromium_page, open_and_render, serve_subprocess


def take(out: Path, serve_args: list[str], settle_ms: int = 4000) -> float:
    """Save the screenshot; returns the seconds to the first rendered frame."""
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
            page.wait_for_timeout(800)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
            return run.first_render_s


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    seconds = take(Path(argv[0]), argv[1:])
    print(f"{argv[0]}: first render after {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
