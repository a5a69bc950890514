"""Fixtures shared by the database tests."""

from __future__ import annotations

import pytest

from store.db import LabelStore


@pytest.fixture
def store():
    """An empty in-memory label store (modules that need a file on disk override this)."""
    with LabelStore.open(":memory:") as s:
        yield s
