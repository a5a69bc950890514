"""Labelling progress against the target (24,000 by default), per scene and per operator, and the rate.

The counts have one definition each, shared with ``binpick db stats`` (``LabelStore.stats``) and
documented in the README (*Counts*); ``tests/viewer/test_counts.py`` checks that both agree:

- a **labelled candidate** has at least one current ``feasible`` or ``infeasible`` label (a
  disputed one counts; a skip is "seen, no opinion" and does not); progress is labelled
  candidates against the target;
- an operator's **labels** are the candidates on which their current label is ``feasible`` or
  ``infeasible``; their **skips** the candidates on which it is ``skip`` (undone labels never count);
- a candidate is **done** for the queue once anyone has a current label on it, skips included.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from annotator.queue import DISPUTED, FEASIBLE, INFEASIBLE, NONE, SKIP

if TYPE_CHECKING:
    from annotator.catalog import SceneCatalog
    from annotator.labels import LabelBook
    from annotator.session import LabellingSession

DEFAULT_TARGET = 24_000


@dataclass(frozen=True)
class SceneProgress:
    """name; labelled: labelled candidates (above); candidates: None until the scene is loaded;
    done: candidates anyone has a current label on, skips included."""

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
    session_labels: int = 0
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


def progress_summary(
    catalog: SceneCatalog, book: LabelBook, target: int, session: LabellingSession | None = None
) -> Progress:
    """Progress of every scene in the catalog (loaded scenes counted from their current labels)."""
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
            scenes.append(SceneProgress(name, 0, catalog.sizes.get(i), error=catalog.errors.get(i)))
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
        session_labels=session.labels_given if session else 0,
        rate_per_hour=session.rate_per_hour() if session else 0.0,
    )
