"""Labelling progress against the target (24,000 by default), per scene and per operator, and the rate."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from annotator.catalog import SceneCatalog
    from annotator.labels import LabelBook
    from annotator.session import LabellingSession

DEFAULT_TARGET = 24_000


@dataclass(frozen=True)
class SceneProgress:
    """name; labelled: candidates with a current label; candidates: None until the scene is loaded."""

    name: str
    labelled: int
    candidates: int | None


@dataclass(frozen=True)
class Progress:
    """Progress over the served scenes. operators: operator -> candidates whose current label is theirs."""

    target: int
    scenes: list[SceneProgress]
    operators: dict[str, int]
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


def progress_summary(
    catalog: SceneCatalog, book: LabelBook, target: int, session: LabellingSession | None = None
) -> Progress:
    """Progress of every scene in the catalog (loaded scenes counted from their current labels)."""
    scenes = []
    operators: Counter[str] = Counter()
    for i, name in enumerate(catalog.names()):
        scene_id = catalog.scene_ids.get(i)
        try:
            state = book.state(scene_id) if scene_id is not None else None
        except KeyError:
            state = None
        if state is None:
            scenes.append(SceneProgress(name, 0, catalog.sizes.get(i)))
            continue
        scenes.append(SceneProgress(name, state.labelled, len(state.ids)))
        names, counts = np.unique(state.operators[state.codes != 0].astype(str), return_counts=True)
        operators.update(dict(zip(names.tolist(), counts.tolist(), strict=True)))
    return Progress(
        target=target,
        scenes=scenes,
        operators=dict(operators),
        session_labels=session.labels_given if session else 0,
        rate_per_hour=session.rate_per_hour() if session else 0.0,
    )
