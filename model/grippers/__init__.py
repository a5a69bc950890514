"""Gripper files installed with the package: ``default.toml`` is the parallel-jaw gripper the sample
scenes and the default model were made for, and the default of every ``--gripper`` flag.

:func:`default_gripper_file` is the one place that says where it is (package data, so an installed
wheel finds it as the checkout does).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def default_gripper_file() -> Path:
    """The default gripper's TOML file (``model/grippers/default.toml``), wherever the package is installed."""
    return Path(str(files(__name__) / "default.toml"))
