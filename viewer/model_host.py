"""What the app's model control (:mod:`viewer.model_control`) needs of the server-wide app.

:class:`viewer.app.BinpickApp` is one; the model control depends on this narrow interface, not on
the app module that builds it (no import cycle).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from annotator.catalog import SceneCatalog
from annotator.grasps import Scorer
from annotator.labels import LabelBook
from viewer.state import GuiState


class ScoredView(Protocol):
    """One client's view, as a model switch sees it: the scene it has open, its scores, its notices."""

    @property
    def state(self) -> GuiState: ...

    def use_scorer(self, scorer: Scorer) -> None:
        """Show another model's scores for the open scene."""
        ...

    def notify(self, title: str, body: str, error: bool = False) -> None: ...


class ModelHost(Protocol):
    """The app whose model is switched: its catalog, label book and scorer in use, its ready views."""

    book: LabelBook
    catalog: SceneCatalog
    scorer: Scorer

    def ready_views(self) -> Sequence[ScoredView]:
        """The client views whose GUI and scene are built."""
        ...
