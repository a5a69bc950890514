"""Latency in the browser: a key press -> the panel's candidate id changing, one or more operators at once.

Each operator is a page of its own browser context (its own localStorage, so its own operator
name) on one ``binpick serve``. A ``keydown`` listener and a ``MutationObserver`` in the page time
the interval from the key press to the moment the panel shows another candidate id, with the
page's own clock (``performance.now()``), so the figure is what the operator sees.

The 3D figure (key press -> selection drawn) hooks the page's websocket worker (:data:`HOOK_3D`):
the arrival of the message batch that moves the selection highlight (``.../candidates/selected``)
is timed, and "drawn" is the first animation frame callback after it, registered after viser's own
render loop asked for that frame, so it runs once that frame's scene is drawn (its commands
issued). With software WebGL the GPU process rasterises behind that, so the callback after it
(``next_frame_*``: that frame's GPU work finished) is reported too.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass, field

#: installed in each page: times key press -> candidate id change in window.__lat, the ids in window.__ids
OBSERVE = """
() => {
  window.__lat = []; window.__ids = []; window.__t0 = null;
  const idNow = () => {
    const m = document.body.innerText.match(/candidate\\s+([0-9a-f]{16})/);
    return m ? m[1] : null;
  };
  window.__id = idNow();
  if (window.__id) window.__ids.push(window.__id);
  document.addEventListener('keydown', () => { window.__t0 = performance.now(); }, true);
  new MutationObserver(() => {
    const id = idNow();
    if (id && id !== window.__id) {
      window.__id = id;
      window.__ids.push(id);
      if (window.__t0 !== null) { window.__lat.push(performance.now() - window.__t0); window.__t0 = null; }
    }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
}
"""
#: installed before the page's scripts (``add_init_script``): wraps ``Worker`` so each message batch
#: moving the selection highlight records [arrival, drawn] (``performance.now()``) in window.__sel3d,
#: and key press -> drawn in window.__lat3d (the first selection drawn after each key press)
HOOK_3D = """
(() => {
  window.__sel3d = []; window.__lat3d = []; window.__k3d = null;
  document.addEventListener('keydown', () => { window.__k3d = performance.now(); }, true);
  const moves = (data) => data && data.type === 'message_batch' && data.messages.some(
    (m) => typeof m.name === 'string' && m.name.endsWith('/candidates/selected'));
  const Base = window.Worker;
  window.Worker = class extends Base {
    set onmessage(handler) {
      super.onmessage = (event) => {
        const arrived = performance.now();
        handler(event);
        if (!moves(event.data)) return;
        const key = window.__k3d;
        window.__k3d = null;
        requestAnimationFrame(() => {
          const drawn = performance.now();
          if (key !== null) window.__lat3d.push(drawn - key);
          // the callback after: once the GPU has finished that frame (software GL works behind it)
          requestAnimationFrame(() => window.__sel3d.push([arrived, drawn, key, performance.now()]));
        });
      };
    }
    get onmessage() { return super.onmessage; }
  };
})();
"""
HAS_CANDIDATE = "() => /candidate\\s+[0-9a-f]{16}/.test(document.body.innerText)"


@dataclass
class LatencyRun:
    """latencies_ms: every key press -> id change, all operators; ids: per operator, the ids shown in order."""

    operators: list[str]
    latencies_ms: list[float]
    ids: dict[str, list[str]] = field(default_factory=dict)
    first_panel_s: float = 0.0
    #: key press -> selection drawn in 3D, and that message's arrival -> drawn, every operator, ms
    latencies_3d_ms: list[float] = field(default_factory=list)
    arrival_to_drawn_ms: list[float] = field(default_factory=list)
    #: key press -> the animation frame callback after that one (the drawn frame's GPU work done), ms
    next_frame_ms: list[float] = field(default_factory=list)

    @property
    def median_ms(self) -> float | None:
        return round(statistics.median(self.latencies_ms), 1) if self.latencies_ms else None

    @property
    def p90_ms(self) -> float | None:
        return p90(self.latencies_ms)


def median(values: list[float]) -> float | None:
    return round(statistics.median(values), 1) if values else None


def p90(values: list[float]) -> float | None:
    """The 90th percentile (the lower of the two values around it), ms; None without values."""
    if not values:
        return None
    ordered = sorted(values)
    return round(ordered[int(0.9 * (len(ordered) - 1))], 1)


def summary(values: list[float]) -> dict[str, float | int | None]:
    """``{"median", "p90", "presses"}`` of latencies in ms."""
    return {"median": median(values), "p90": p90(values), "presses": len(values)}


def key_to_next(browser, url: str, operators: list[str], presses: int, key: str = "f") -> LatencyRun:
    """Open one page per operator (named through its localStorage), then press ``key`` ``presses``
    times on every page, the pages' presses at the same moment; returns what the pages measured."""
    pages = []
    t0 = time.monotonic()
    for name in operators:
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        context.add_init_script(f"localStorage.setItem('viser-user:binpick.operator', {name!r});")
        context.add_init_script(HOOK_3D)
        page = context.new_page()
        page.goto(url)
        pages.append(page)
    for page, name in zip(pages, operators, strict=True):
        page.wait_for_function(HAS_CANDIDATE, timeout=180_000)
        page.wait_for_function(f"() => document.body.innerText.includes({name + ':'!r})", timeout=60_000)
    first_panel_s = time.monotonic() - t0
    pages[0].wait_for_timeout(1500)  # the cloud finishes streaming in
    for page in pages:
        page.evaluate(OBSERVE)
    for page in pages:
        page.evaluate("() => { window.__lat3d.length = 0; window.__sel3d.length = 0; window.__k3d = null; }")
    for _ in range(presses):
        counts = [page.evaluate("() => [window.__lat.length, window.__lat3d.length]") for page in pages]
        for page in pages:
            page.keyboard.press(key)
        for page, (n, n3) in zip(pages, counts, strict=True):
            try:
                page.wait_for_function(
                    f"() => window.__lat.length > {n} && window.__lat3d.length > {n3}", timeout=20_000
                )
            except Exception:  # the queue ran dry, or a press got lost: it has no latency
                pass
    run = LatencyRun(list(operators), [], {}, first_panel_s)
    for page, name in zip(pages, operators, strict=True):
        run.latencies_ms += [float(x) for x in page.evaluate("() => window.__lat")]
        run.latencies_3d_ms += [float(x) for x in page.evaluate("() => window.__lat3d")]
        selections = [row for row in page.evaluate("() => window.__sel3d") if row[2] is not None]
        run.arrival_to_drawn_ms += [float(d - a) for a, d, _k, _n in selections]
        run.next_frame_ms += [float(n - k) for _a, _d, k, n in selections]
        run.ids[name] = list(page.evaluate("() => window.__ids"))
        page.context.close()
    return run


def first_render_breakdown(page, url: str, timeout_s: float = 180.0, min_variance: float = 60.0) -> dict[str, float]:
    """Where the first render's time goes, seconds from the navigation start: the page's own load
    (``load_s``: HTML, JavaScript, CSS), the websocket connected (``connected_s``), the panel
    showing the first candidate (``panel_s``: the scene's GUI messages applied) and a canvas that is
    no longer blank (``first_render_s``: points uploaded, shaders compiled, a frame drawn)."""
    from bench.browser import canvas_variance

    console: list[tuple[float, str]] = []
    t0 = time.monotonic()
    page.on("console", lambda msg: console.append((time.monotonic() - t0, msg.text)))
    page.goto(url, wait_until="load")
    load_s = time.monotonic() - t0
    deadline = t0 + timeout_s
    while not any("Connected" in text for _, text in console):
        if time.monotonic() > deadline:
            raise TimeoutError(f"no websocket connection within {timeout_s} s")
        page.wait_for_timeout(50)
    connected_s = next(t for t, text in console if "Connected" in text)
    page.wait_for_function(HAS_CANDIDATE, timeout=timeout_s * 1000)
    panel_s = time.monotonic() - t0
    while canvas_variance(page.screenshot()) < min_variance:
        if time.monotonic() > deadline:
            raise TimeoutError(f"canvas still blank after {timeout_s} s")
        page.wait_for_timeout(200)
    return {
        "load_s": round(load_s, 2),
        "connected_s": round(connected_s, 2),
        "panel_s": round(panel_s, 2),
        "first_render_s": round(time.monotonic() - t0, 2),
    }


def browser_benchmark(scene_args: list[str], presses: int = 20) -> dict[str, object] | None:
    """``binpick bench``'s browser figures on a fresh ``binpick serve SCENE_ARGS`` (its own database):
    ``browser_key_to_next_ms`` (median and p90, one operator and two at once) and the first
    render's breakdown. None when Chromium or playwright is missing."""
    import tempfile
    from pathlib import Path

    from bench.browser import CHROMIUM, CHROMIUM_ARGS, serve_subprocess

    if not CHROMIUM.exists():
        return None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            latency: dict[str, dict[str, float | int | None]] = {}
            latency_3d: dict[str, dict[str, float | int | None]] = {}
            load = {"before": [round(x, 2) for x in os.getloadavg()]}
            for name, operators in (("one", ["ana"]), ("two", ["ana", "ben"])):
                db = Path(tmp) / f"{name}.db"
                with serve_subprocess([*scene_args, "--db", str(db)]) as served:
                    if name == "one":
                        page = browser.new_page(viewport={"width": 1280, "height": 800})
                        out["browser_first_render"] = first_render_breakdown(page, served.url)
                        page.close()
                    run = key_to_next(browser, served.url, operators, presses)
                latency[name] = {"median": run.median_ms, "p90": run.p90_ms, "presses": len(run.latencies_ms)}
                latency_3d[name] = {
                    **summary(run.latencies_3d_ms),
                    "arrival_to_drawn_median": median(run.arrival_to_drawn_ms),
                    "next_frame_median": median(run.next_frame_ms),
                    "next_frame_p90": p90(run.next_frame_ms),
                }
            load["after"] = [round(x, 2) for x in os.getloadavg()]
            out["browser_key_to_next_ms"] = latency
            out["browser_key_to_3d_ms"] = latency_3d
            out["browser_load_average"] = load
        finally:
            browser.close()
    return out
