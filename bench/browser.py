"""Drive ``binpick serve`` in headless Chromium (the browser benchmark, the real-browser tests, tools.screenshot).

Needs Debian's ``chromium`` (``/usr/bin/chromium``) and the ``playwright`` Python package (no
browser download: the system Chromium is launched, with software WebGL through SwiftShader).
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

CHROMIUM = Path(os.environ.get("BINPICK_CHROMIUM", "/usr/bin/chromium"))
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--headless=new",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ROOT = Path(__file__).resolve().parent.parent
VIEWPORT = {"width": 1280, "height": 800}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class ServeProcess:
    """A ``binpick serve`` subprocess; ``url`` once it printed its address."""

    process: subprocess.Popen
    url: str
    output: list[str] = field(default_factory=list)


@contextlib.contextmanager
def serve_subprocess(args: list[str], timeout_s: float = 180.0) -> Iterator[ServeProcess]:
    """Start ``binpick serve ARGS`` (on a free port unless ``--port`` is given); stop it afterwards."""
    if "--port" not in args:
        args = [*args, "--port", str(free_port())]
    cmd = [sys.executable, "-c", "import sys; from cli.main import main; sys.exit(main())", "serve", *args]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    url = None
    assert proc.stdout is not None
    try:
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                if proc.poll() is not None:
                    break
                continue
            lines.append(line.rstrip())
            if line.startswith("binpick serve: http://"):
                url = line.split()[2]
                break
        if url is None:
            raise RuntimeError("binpick serve did not start:\n" + "\n".join(lines))
        yield ServeProcess(proc, url, lines)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def canvas_variance(png: bytes, panel_px: int = 420) -> float:
    """Pixel variance of the middle of a screenshot's 3D canvas (its left part, right of it is
    viser's panel): the centre half each way, where the view looks at the scene, so viser's
    notifications and axes gizmo in the corners do not count (a blank view scores 0)."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    canvas = img[:, : max(img.shape[1] - panel_px, 1)]
    h, w = canvas.shape
    return float(canvas[h // 4 : max(3 * h // 4, 1), w // 4 : max(3 * w // 4, 1)].astype(np.float64).var())


@dataclass
class BrowserRun:
    """What one visit found: seconds to the websocket connection and to a rendered scene."""

    connected_s: float
    first_render_s: float
    console: list[str]
    screenshot: bytes


def open_and_render(page, url: str, timeout_s: float = 120.0, min_variance: float = 60.0) -> BrowserRun:
    """Load the app, wait for viser's "Connected!" and then for a canvas that is not blank."""
    console: list[str] = []
    page.on("console", lambda msg: console.append(msg.text))
    t0 = time.monotonic()
    page.goto(url)
    deadline = t0 + timeout_s
    while not any("Connected" in m for m in console):
        if time.monotonic() > deadline:
            raise TimeoutError(f"no websocket connection within {timeout_s} s; console: {console[-10:]}")
        page.wait_for_timeout(100)
    connected = time.monotonic() - t0
    shot = page.screenshot()
    while canvas_variance(shot) < min_variance:
        if time.monotonic() > deadline:
            raise TimeoutError(f"canvas still blank after {timeout_s} s")
        page.wait_for_timeout(250)
        shot = page.screenshot()
    page.wait_for_timeout(1500)  # let the point cloud finish streaming in
    shot = page.screenshot()
    return BrowserRun(connected, time.monotonic() - t0, console, shot)


@contextlib.contextmanager
def chromium_page() -> Iterator:
    """A fresh page of headless system Chromium (1280 x 800)."""
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        raise FileNotFoundError(f"{CHROMIUM} not found: install Debian's chromium (apt-get install -y chromium)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            yield page
        finally:
            browser.close()
