"""The one JSON reader and the one JSON normaliser of the project.

- :func:`read_json` / :func:`parse_json`: a JSON file's (or bytes') parsed content; a missing file is a :class:`NotFoundError`, an
  unreadable one (permissions, not UTF-8, not JSON) the caller's error class, each one line
  naming the file.
- :func:`json_safe`: any value made of dicts, lists, tuples, numpy arrays and scalars, paths and
  objects with ``to_dict`` as plain JSON types (NaN and infinity as None unless ``finite=False``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from store.errors import BinpickError, NotFoundError


def read_json(
    path: Path | str, what: str = "", error: type[BinpickError] = BinpickError, missing: str | None = None
) -> Any:
    """The parsed content of the JSON file ``path``.

    what: what the file holds, for the message ``PATH: cannot read WHAT (reason)`` raised as
    ``error``; missing: the message of the :class:`NotFoundError` raised when there is no file
    (default ``PATH: no such file``).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise NotFoundError(missing or f"{path}: no such file") from None
    except OSError as reason:
        raise error(f"{path}: cannot read{' ' + what if what else ''} ({reason})") from None
    return parse_json(raw, f"{path}: cannot read{' ' + what if what else ''}", error)


def parse_json(raw: bytes, label: str, error: type[BinpickError] = BinpickError) -> Any:
    """The parsed content of the JSON bytes ``raw`` (a file's or an archive member's): not UTF-8,
    not JSON or nested too deeply to parse is one ``error``, ``"LABEL (reason)"``."""
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as reason:
        raise error(f"{label} ({reason})") from None
    except RecursionError:
        raise error(f"{label} (JSON nested too deeply)") from None


def json_safe(value: Any, finite: bool = True) -> Any:
    """``value`` as plain JSON types: dict keys as strings, tuples and arrays as lists, numpy
    scalars as Python numbers, paths as strings, objects with ``to_dict`` as their dict; NaN and
    infinity as None (strict JSON) unless ``finite`` is False. Other values are returned as they are."""
    if hasattr(value, "to_dict") and not isinstance(value, dict | np.ndarray):
        value = value.to_dict()
    if isinstance(value, dict):
        return {str(k): json_safe(v, finite) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v, finite) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist(), finite)
    if isinstance(value, np.generic):
        value = value.item()
    if finite and isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value
