"""What ``binpick serve`` decides for every client of the app (:class:`AppConfig`).

Kept free of viser so that the command line can parse it before the viewer is imported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from annotator.hotkeys import Hotkeys
from store.db.connection import OPERATOR_PATIENCE, WritePatience
from store.errors import ConfigError

#: points drawn by default (the display only: sampling, crops and hints use every point). A
#: software-rendered browser (SwiftShader, 2 cores) draws a frame of 300k points in about a second
#: and first renders them in ~25 s; at 80k, a few hundred ms and ~10-15 s. The View tab's "Full
#: resolution cloud" (``serve --max-points``) draws more.
DEFAULT_MAX_POINTS = 80_000


@dataclass(frozen=True)
class AppConfig:
    """What ``binpick serve`` decides for every client."""

    operator: str = ""
    hotkeys: Hotkeys = field(default_factory=Hotkeys)
    target: int = 24_000
    order: str = "uncertain"
    max_points: int = DEFAULT_MAX_POINTS
    #: the labelling guideline (markdown; raw HTML in it is shown as text), a tab when given
    guide: str | None = None
    #: the Picks tab comes first and each new tab opens the first failed attempt (``serve --picks``)
    picks_first: bool = False
    #: where retrains started in the app write their checkpoints (None: ``models/`` beside the database)
    models_dir: Path | None = None
    #: how long the app's writes (labels, undo, leases, scenes) wait for another process's write
    #: lock before the operator is told (the store the app serves is set to it)
    write_patience: WritePatience = OPERATOR_PATIENCE

    def __post_init__(self) -> None:
        if not isinstance(self.write_patience, WritePatience):
            raise ConfigError(f"write_patience: expected a WritePatience, got {self.write_patience!r}")
