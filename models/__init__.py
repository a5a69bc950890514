"""The committed model checkpoints, as data: ``default/`` is installed with the package, the others
(``v1/``, ``v2/``: earlier defaults the tests and benchmarks still load) stay in the checkout.

Each checkpoint is a folder with ``model.safetensors`` (the weights), ``model.json`` (configs and
metrics) and ``README.md`` (its model card). Code reaches the default through
:func:`default_checkpoint`, never through the checkout's path, so that an installed wheel finds it.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def default_checkpoint() -> Path:
    """The default model's checkpoint folder (``models/default/``), wherever the package is installed."""
    return Path(str(files(__name__) / "default"))
