"""The one rule for operator names, used by every writer of label events.

The app's operator field, ``binpick serve --operator``, ``binpick db import-labels`` and
:class:`store.db.LabelStore`'s writes all check names here, so a name that reaches the database
(and from there every operator's page) is always one this rule allows: 1-64 characters of
letters, digits, spaces and ``- _ . @`` after stripping surrounding spaces. ``robot`` and
``ground-truth`` are reserved for events of the sources that own them (``robot``: pick outcomes,
``ground-truth``: synthetic labels), compared without case.
"""

from __future__ import annotations

from store.errors import ConfigError

MAX_LENGTH = 64
ALLOWED_PUNCTUATION = "-_.@ "
#: reserved name -> the only source that may write events under it
RESERVED: dict[str, str] = {"robot": "robot", "ground-truth": "synthetic"}
RULE = f"use 1-{MAX_LENGTH} letters, digits, spaces or - _ . @"


def operator_problem(name: object, source: str = "human") -> str | None:
    """Why ``name`` cannot be an operator of an event from ``source`` (None when it can)."""
    if not isinstance(name, str):
        return f"expected a name, got {name!r}"
    stripped = name.strip()
    if not stripped or len(stripped) > MAX_LENGTH:
        return f"{name!r}: {RULE}"
    if any(not (ch.isalnum() or ch in ALLOWED_PUNCTUATION) for ch in stripped):
        return f"{name!r}: {RULE}"
    owner = RESERVED.get(stripped.lower())
    if owner is not None and source != owner:
        return f"{stripped!r} is reserved for {owner} events"
    return None


def check_operator(name: object, source: str = "human") -> str:
    """The stripped name; :class:`store.errors.ConfigError` when the rule refuses it."""
    problem = operator_problem(name, source)
    if problem:
        raise ConfigError(f"operator {problem}")
    assert isinstance(name, str)
    return name.strip()
