"""Labelling progress against the target (24,000 by default), per scene and per operator, and the rate.

The counts have one definition each, shared with ``binpick db stats`` (``LabelStore.stats``) and
documented in the README (*Counts*); ``tests/viewer/test_counts.py`` checks that both agree:

- a **labelled candidate** has at least one current ``feasible`` or ``infeasible`` label (a
  disputed one counts; a skip is "seen, no opinion" and does not); progress is labelled
  candidates against the target;
- an operator's **labels** are the candidates on which their current label is ``feasible`` or
  ``infeasible``; their **skips** the candidates on which it is ``skip`` (undone labels never count);
- a candidate is **done** for the queue once anyone has a current label on it, skips included;
- a session's (a browser tab's) **decisions** are the candidates on which the current label it
  wrote is still current (a relabel replaces one, an undo removes one), split into labels and
  skips as above; the label events themselves (relabels and undos included) are only the history.

A scene the app has open is counted from its labels in memory (:class:`annotator.labels.LabelBook`,
the same definitions); a scene it has not opened, from the database (:class:`StoredCounts`), so
every scene of the list has its counts from the start.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from annotator.queue import DISPUTED, FEASIBLE, INFEASIBLE, NONE, SKIP
from store.db.stats import SceneCounts

if TYPE_CHECKING:
    from annotator.catalog import SceneCatalog, SceneEntry
    from annotator.labels import LabelBook
    from annotator.session import LabellingSession

DEFAULT_TARGET = 24_000


@dataclass(frozen=True)
class SceneProgress:
    """name; labelled: labelled candidates (above); candidates: None while the scene is neither
    loaded nor in the database (never sampled); done: candidates anyone has a current label on,
    skips included."""

    name: str
    labelled: int
    candidates: int | None
    done: int = 0
    error: str | None = None


@dataclass(frozen=True)
class Progress:
    """Progress over the served scenes. operators: operator -> their labels; skips: operator -> their skips."""

    target: int
    scenes: list[SceneProgress]
    operators: dict[str, int]
    skips: dict[str, int] = field(default_factory=dict)
    #: this session's decisions (module docstring): labels, skips
    session_labels: int = 0
    session_skips: int = 0
    rate_per_hour: float = 0.0
    extra: dict[str, int] = field(default_factory=dict)

    @property
    def total_labelled(self) -> int:
        return sum(s.labelled for s in self.scenes)

    def hours_left(self) -> float | None:
        """Operator hours to the target at the current rate (None before a rate is known)."""
        if self.rate_per_hour <= 0:
            return None
        return max(self.target - self.total_labelled, 0) / self.rate_per_hour


def labelled_count(codes: np.ndarray) -> int:
    """Labelled candidates among overall label codes (N,): feasible, infeasible or disputed."""
    return int(np.isin(codes, (FEASIBLE, INFEASIBLE, DISPUTED)).sum())


class StoredCounts:
    """The database's :class:`store.db.stats.SceneCounts`, found by a catalog entry's file and
    capture: the counts of the scenes the app has not opened. Read once and again when labels
    change elsewhere (:meth:`read`); the app's own labels are in scenes it has open."""

    def __init__(self, counts: list[SceneCounts] | None = None) -> None:
        self.by_scene = {c.scene_id: c for c in counts or []}
        self._by_file: dict[tuple[str, str | None], list[SceneCounts]] = {}
        for c in counts or []:
            self._by_file.setdefault((_resolved(c.path), c.capture), []).append(c)
        self._by_path: dict[str, list[SceneCounts]] = {}
        for c in counts or []:
            self._by_path.setdefault(_resolved(c.path), []).append(c)
        #: (entry path, capture) -> its counts: a panel update resolves no path twice
        self._found: dict[tuple[Path, str | None], SceneCounts | None] = {}

    @classmethod
    def read(cls, book: LabelBook) -> StoredCounts:
        return cls(book.store.scene_counts())

    def of_entry(self, entry: SceneEntry) -> SceneCounts | None:
        """The counts of the scene ``entry`` names (its file and capture; a file of one scene when
        the entry names no capture); None when the database has no such scene (or several)."""
        if entry.path is None:
            return None
        key = (entry.path, entry.capture)
        if key not in self._found:
            path = _resolved(entry.path)
            found = self._by_file.get((path, entry.capture))
            if not found and entry.capture is None:
                found = self._by_path.get(path)
            self._found[key] = found[0] if found and len(found) == 1 else None
        return self._found[key]


def _resolved(path: Path) -> str:
    try:
        return str(Path(path).resolve())
    except OSError:
        return str(path)


def progress_summary(
    catalog: SceneCatalog,
    book: LabelBook,
    target: int,
    session: LabellingSession | None = None,
    stored: StoredCounts | None = None,
) -> Progress:
    """Progress of every scene in the catalog: loaded scenes counted from their current labels,
    the others from ``stored`` (the database's counts; without it they count nothing)."""
    scenes = []
    operators: Counter[str] = Counter()
    skips: Counter[str] = Counter()
    for i, name in enumerate(catalog.names()):
        scene_id = catalog.scene_ids.get(i)
        try:
            state = book.state(scene_id) if scene_id is not None else None
        except KeyError:
            state = None
        if state is None:
            counts = None if stored is None else stored.of_entry(catalog.entries[i])
            error = catalog.errors.get(i)
            if counts is None:
                scenes.append(SceneProgress(name, 0, catalog.sizes.get(i), error=error))
                continue
            scenes.append(SceneProgress(name, counts.labelled, counts.candidates, counts.done, error))
            operators.update(counts.labels)
            skips.update(counts.skips)
            continue
        scenes.append(
            SceneProgress(name, labelled_count(state.codes), len(state.ids), int((state.codes != NONE).sum()))
        )
        for operator, codes in state.by_operator.items():
            operators[operator] += int(np.isin(codes, (FEASIBLE, INFEASIBLE)).sum())
            skips[operator] += int((codes == SKIP).sum())
    return Progress(
        target=target,
        scenes=scenes,
        operators={k: v for k, v in operators.items() if v},
        skips={k: v for k, v in skips.items() if v},
        session_labels=session.decisions().labels if session else 0,
        session_skips=session.decisions().skips if session else 0,
        rate_per_hour=session.rate_per_hour() if session else 0.0,
    )
