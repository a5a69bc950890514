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


def printable(text: str) -> str:
    """``text`` on one line that a terminal shows as it is: control characters (newlines, escape
    sequences in a file name, ...) are written as Python escapes (``\\n``, ``\\x1b``)."""
    return "".join(ch if ch.isprintable() or ch == " " else ascii(ch)[1:-1] for ch in text)
