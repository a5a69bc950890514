"""Tools for the repository, apart from the benchmarks and not shipped in the wheel.

- :mod:`tools.screenshot`: the screenshots in ``docs/screenshots/`` (``binpick serve`` in headless
  Chromium, through :mod:`bench.browser`);
- :mod:`tools.sample_picks`: ``sample_scenes/picks.jsonl``, the sample robot attempts.

They sit on top of every package (they may import ``cli`` and ``bench``; no product package imports
them: ``tests/test_layers.py``). Run them as ``python -m tools.<name>`` from the checkout.
"""
