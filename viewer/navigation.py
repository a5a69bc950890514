"""Finding things to show: what the "Go to" field asks for, the scene holding a candidate, the next
scene with work left. Plain functions of the catalog, the store and the progress; no GUI."""

from __future__ import annotations

import re
from dataclasses import dataclass

from annotator.catalog import SceneCatalog
from annotator.progress import Progress
from store.candidates import hex_to_id
from store.db import LabelStore
from store.errors import BinpickError


@dataclass(frozen=True)
class GoTo:
    """What the "Go to" field's text names: a robot attempt (``pick_id``), a candidate
    (``candidate_id``), or neither (``error``, the operator's message); all None for empty text."""

    pick_id: int | None = None
    candidate_id: int | None = None
    error: str | None = None


def parse_go_to(text: str) -> GoTo:
    """``#12`` / ``pick 12`` / ``12``: an attempt; 16 hex digits (as the panel and ``binpick report``
    print them): a candidate id; anything else: an error."""
    text = text.strip().lower()
    if not text:
        return GoTo()
    pick = re.fullmatch(r"(?:pick\s*:?\s*|#)?([0-9]{1,15})", text)
    if pick:  # a robot attempt by its id (as the Picks tab lists it: #12)
        return GoTo(pick_id=int(pick.group(1)))
    if not re.fullmatch(r"[0-9a-f]{16}", text):
        return GoTo(error=f"{text!r} is neither a candidate id (16 hex digits) nor a pick (#12)")
    return GoTo(candidate_id=hex_to_id(text))


def scene_index_of_scene(catalog: SceneCatalog, store: LabelStore, scene_id: str) -> int | None:
    """The catalog index of scene ``scene_id`` (loaded, or found by its recorded path and capture)."""
    for i, sid in catalog.scene_ids.items():
        if sid == scene_id:
            return i
    try:
        record = store.scene(scene_id)
    except BinpickError:
        return None
    path = record.path.resolve()
    for i, entry in enumerate(catalog.entries):
        if entry.path is not None and entry.path.resolve() == path and entry.capture == record.capture:
            return i
    for i, entry in enumerate(catalog.entries):  # a reader's own choice of capture
        if entry.path is not None and entry.path.resolve() == path and entry.capture is None:
            return i
    return None


def scene_index_of_candidate(catalog: SceneCatalog, store: LabelStore, candidate_id: int) -> int | None:
    """The catalog index of the scene holding ``candidate_id`` (from the database)."""
    try:
        scene_id = store.candidate_scene(candidate_id)
    except BinpickError:
        return None
    return scene_index_of_scene(catalog, store, scene_id)


def next_scene_with_work(catalog: SceneCatalog, progress: Progress, current: int) -> int | None:
    """The next scene in the list after ``current`` (wrapping round) that still has unlabelled
    candidates and did not fail to load."""
    n = len(catalog)
    scenes = progress.scenes
    for step in range(1, n):
        i = (current + step) % n
        if i in catalog.errors:
            continue
        total = scenes[i].candidates
        if total is None or scenes[i].done < total:
            return i
    return None
