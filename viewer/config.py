"""What ``binpick serve`` decides for every client of the app (:class:`AppConfig`).

Kept free of viser so that the command line parses it before the viewer is imported: ``binpick
serve`` takes ``--operator``, ``--order``, ``--target``, ``--max-points`` and ``--models-dir`` from
its fields directly (their docstrings are the flags' help); the fields marked ``tyro.conf.Suppress``
hold what the command builds from its own flags (the hotkeys and guide files read, the write
patience from ``--write-patience-s``, ``picks_first`` from ``--picks``) and have no flag.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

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
    """Operator name given to each browser tab at first (default: none, each tab must enter one)."""
    hotkeys: Annotated[Hotkeys, tyro.conf.Suppress] = field(default_factory=Hotkeys)
    """The keys of the label, move, undo, help and centre actions."""
    target: int = 24_000
    """Number of labels aimed for (progress bar)."""
    order: str = "uncertain"
    """Queue order: uncertain (score nearest 0.5 first), score, random or scene."""
    max_points: int = DEFAULT_MAX_POINTS
    """Points of a scene drawn in the browser by default (display only; full resolution on request in the app)."""
    guide: Annotated[str | None, tyro.conf.Suppress] = None
    """The labelling guideline (markdown; raw HTML in it is shown as text), a tab when given."""
    picks_first: Annotated[bool, tyro.conf.Suppress] = False
    """The Picks tab comes first and each new tab opens the first failed attempt (``serve --picks``)."""
    models_dir: Path | None = None
    """Where retrains started in the Model tab write their checkpoints (default: models/ beside --db)."""
    write_patience: Annotated[WritePatience, tyro.conf.Suppress] = OPERATOR_PATIENCE
    """How long the app's writes (labels, undo, leases, scenes) wait for another process's write
    lock before the operator is told (the store the app serves is set to it)."""

    def __post_init__(self) -> None:
        if not isinstance(self.write_patience, WritePatience):
            raise ConfigError(f"write_patience: expected a WritePatience, got {self.write_patience!r}")
