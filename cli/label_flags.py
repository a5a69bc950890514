"""The label-rule flags of ``binpick retrain``, ``report`` and ``export`` (``--source``,
``--disagreements``), parsed into :class:`annotator.labelled_data.LabelRule`.

The flags spell the rule for a command line (one ``--source`` flag taking several sources, the
choices listed in the help); their defaults are the rule's. Imports nothing heavy, so the
commands parse their flags before the database code is loaded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from annotator.labelled_data import LabelRule

Source = Literal["human", "robot", "import", "synthetic"]


@dataclass
class LabelRuleFlags:
    """Which labels count (:class:`annotator.labelled_data.LabelRule`)."""

    source: tuple[Source, ...] = ("human", "import")
    """Label sources that count."""
    disagreements: Literal["exclude", "majority"] = "exclude"
    """Candidates whose operators disagree: leave out, or take the majority (ties left out)."""

    def rule(self) -> LabelRule:
        from annotator.labelled_data import LabelRule

        return LabelRule(sources=tuple(self.source), disagreements=self.disagreements)
