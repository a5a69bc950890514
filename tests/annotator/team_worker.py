"""One labelling process of the two-process test: its own store connection, catalog and session."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from annotator.catalog import SceneCatalog, SceneEntry
from annotator.grasps import SamplerQualityScorer
from annotator.labels import LabelBook
from annotator.session import LabellingSession
from store.candidates import candidate_ids
from store.db import LabelStore
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene

N_CANDIDATES = 1000


def many_candidates(scene):
    """N_CANDIDATES box grasps with distinct ids (the rows alone are too close to tell apart)."""
    c = box_candidates(scene, N_CANDIDATES)
    shift = np.zeros_like(c.contacts_uv)
    shift[:, :, 0] = np.arange(N_CANDIDATES, dtype=np.float32)[:, None]
    return dataclasses.replace(c, ids=candidate_ids(scene.scene_id, c.contacts_uv + shift))


def open_session(db: Path, operator: str, holder: str) -> tuple[LabelStore, LabellingSession]:
    store = LabelStore.open(db)
    book = LabelBook(store)
    catalog = SceneCatalog(
        [SceneEntry("box", scene=box_scene(0))], None, many_candidates, SamplerQualityScorer(GRIPPER), GRIPPER, book
    )
    session = LabellingSession(book, catalog.scorer, operator, lease_holder=holder)
    session.open_scene(catalog.get(0))
    return store, session


def label_until_done(session: LabellingSession, limit: int) -> int:
    """Label what the queue serves until it serves nothing (or ``limit`` labels); returns the count."""
    n = 0
    while session.selected is not None and n < limit:
        session.label("feasible" if n % 2 else "infeasible")
        n += 1
        if session.selected is None:
            session.book.refresh(session.grasps.scene_id)  # others' labels, then try again
            session.next()
    return n


if __name__ == "__main__":
    db, operator, ready = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
    store, session = open_session(db, operator, f"proc-{operator}")
    ready.write_text("ready")
    while not (ready.parent / "go").exists():
        pass
    print(label_until_done(session, N_CANDIDATES))
    store.close()
