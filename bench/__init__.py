"""Benchmarks, sweeps and the two clients that drive the app for them (and for the tests).

``binpick bench`` (:mod:`cli.bench`) runs the sections listed in :data:`bench.suite.SECTIONS`;
each section is a module here with ``run(quick: bool) -> dict``. Also here: :mod:`bench.sweep`
(speed against accuracy of network configurations), :mod:`bench.fake_browser` (a websocket client
speaking viser's protocol) and :mod:`bench.browser` (headless Chromium on a ``binpick serve``
subprocess). The benchmarks call the domain packages (store, model, annotator, viewer, sim), never
``cli`` (``tests/test_layers.py``: ``cli.bench`` imports this package); the browser benchmark runs
``binpick serve`` as a program. Tools that are not benchmarks (screenshots, the sample pick log)
are in ``tools/``.
"""
