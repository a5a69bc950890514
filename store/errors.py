"""Errors that cross layer boundaries.

Every error a user can cause (bad file, bad value, bad flag) is a :class:`BinpickError`. The CLI
turns one into a single line on stderr and exit status 2; the app shows it as a notification.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import fields
from typing import Any


class BinpickError(Exception):
    """A user-facing error: ``str(error)`` is one line naming the file or value and the problem."""


class SceneFormatError(BinpickError):
    """A scene file is missing, of an unknown kind, truncated, corrupt or inconsistent."""


class ConfigError(BinpickError):
    """A configuration value (gripper, camera, model, CLI flag) is invalid; names the field."""


class NotFoundError(BinpickError):
    """A file, folder, checkpoint or record the caller named does not exist."""


class SceneNotFoundError(SceneFormatError, NotFoundError):
    """A scene file (or a file of an Ensenso file camera) the caller named does not exist."""


def printable(text: str) -> str:
    """``text`` on one line that a terminal shows as it is: control characters (newlines, escape
    sequences in a file name, ...) are written as Python escapes (``\\n``, ``\\x1b``)."""
    return "".join(ch if ch.isprintable() or ch == " " else ascii(ch)[1:-1] for ch in text)


def check_fields(data: Iterable[str], cls: Any, origin: str, noun: str = "field", list_known: bool = False) -> set[str]:
    """The one ``from_dict`` check: raise :class:`ConfigError` ``ORIGIN: unknown NOUN(s) a, b`` when
    ``data`` has keys that are not fields of the dataclass ``cls`` (with ``; known: ...`` if
    ``list_known``). Returns the field names."""
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        known = f"; known: {', '.join(sorted(names))}" if list_known else ""
        raise ConfigError(f"{origin}: unknown {noun}(s) {', '.join(unknown)}{known}")
    return names
