"""Errors that cross layer boundaries.

Every error a user can cause (bad file, bad value, bad flag) is a :class:`BinpickError`. The CLI
turns one into a single line on stderr and exit status 2; the app shows it as a notification.
"""

from __future__ import annotations


class BinpickError(Exception):
    """A user-facing error: ``str(error)`` is one line naming the file or value and the problem."""


class SceneFormatError(BinpickError):
    """A scene file is missing, of an unknown kind, truncated, corrupt or inconsistent."""


class ConfigError(BinpickError):
    """A configuration value (gripper, camera, model, CLI flag) is invalid; names the field."""
