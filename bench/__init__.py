"""Benchmarks, sweeps and the test harness that drives the app (not part of the product layers).

``binpick bench`` (:mod:`cli.bench`) runs the sections listed in :data:`bench.suite.SECTIONS`;
each section is a module here with ``run(quick: bool) -> dict``. Also here: :mod:`bench.sweep`
(speed against accuracy of network configurations), :mod:`bench.fake_browser` (a websocket client
speaking viser's protocol), :mod:`bench.browser` (headless Chromium) and :mod:`bench.screenshot`.
This package sits at the command-line level: it may import every layer and start ``binpick``.
"""
