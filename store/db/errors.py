"""Errors of the label database; each is a :class:`store.errors.BinpickError` (one clear line)."""

from __future__ import annotations

from store import errors
from store.errors import BinpickError


class StoreError(BinpickError):
    """The database file cannot be used: not a binpick database, unreadable, corrupt."""


class SchemaVersionError(StoreError):
    """The database was written by a newer binpick (a schema migration this version does not know)."""


class NotFoundError(StoreError, errors.NotFoundError):
    """A scene, candidate, model or event the caller named is not in the database."""


class LabelError(StoreError):
    """A label event value is invalid: label, source, operator, time or a field of an import line."""


class ImportFormatError(LabelError):
    """A line of a JSON Lines label file is bad; the message names the file and the line number."""


class StoreBusyError(StoreError):
    """Another process held the write lock for longer than the retry budget allows."""


class StoreFullError(StoreError):
    """The disk (or the database's ``max_page_count``) is full: the write was rolled back."""
