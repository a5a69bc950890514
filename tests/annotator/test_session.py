from __future__ import annotations

import numpy as np
import pytest

from annotator.catalog import SceneCatalog, SceneEntry
from annotator.grasps import SamplerQualityScorer
from annotator.labels import LabelBook
from annotator.progress import progress_summary
from annotator.queue import DISPUTED, FEASIBLE, INFEASIBLE, NONE, CandidateFilter
from annotator.session import RATE_MIN_LABELS, Decisions, LabellingSession
from store.db import LabelStore
from store.errors import BinpickError, ConfigError
from store.operators import check_operator
from tests.annotator.synthetic import GRIPPER, box_candidates, box_scene


@pytest.fixture
def catalog():
    store = LabelStore.open(":memory:")
    book = LabelBook(store)
    entries = [SceneEntry(f"box-{i}", scene=box_scene(i)) for i in range(3)]
    yield SceneCatalog(entries, None, box_candidates, SamplerQualityScorer(GRIPPER), GRIPPER, book, cache_size=2)
    store.close()


def session(catalog, operator="ana", **kw):
    s = LabellingSession(catalog.book, catalog.scorer, operator, **kw)
    s.open_scene(catalog.get(0))
    return s


def test_label_advances_and_undo_goes_back(catalog):
    s = session(catalog)
    q = s.queue.copy()
    assert s.selected == q[0]
    d = s.label("feasible")
    assert s.selected == q[1] and s.labels.codes[q[0]] == FEASIBLE
    assert catalog.book.store.current_labels() == {d.candidate_id: "feasible"}
    assert s.undo().undoes_event_id == d.event_id
    assert s.selected == q[0] and s.labels.codes[q[0]] == NONE and not s.recent


def test_next_skips_what_others_labelled_and_wraps_round(catalog):
    ana, ben = session(catalog, "ana"), session(catalog, "ben")
    q = ana.queue.copy()
    ben.label("feasible")  # ben labels q[0]
    ben.label("feasible")  # and q[1]
    ana.next()
    assert ana.selected == q[2]
    for _ in range(len(q)):
        ana.next()
    assert ana.selected not in (q[0], q[1])  # wrapping round still skips them


def test_skip_labelled_by_me_gives_the_same_grasps_to_every_operator(catalog):
    ana = session(catalog, "ana", skip_labelled_by="me")
    ben = session(catalog, "ben", skip_labelled_by="me")
    ben.label("infeasible")
    ana.label("feasible")  # the same head candidate: now disputed
    head = int(ana.queue[0])
    assert ana.labels.codes[head] == DISPUTED
    assert {d.labels["ana"] for d in catalog.book.store.disagreements()} == {"feasible"}


def test_relabel_changes_a_recent_decision(catalog):
    s = session(catalog)
    first = s.selected
    old = s.label("feasible")
    s.label("skip")
    new = s.relabel(old.event_id, "infeasible")
    assert s.labels.codes[first] == INFEASIBLE and s.selected == first
    assert s.recent[0].event_id == new.event_id
    with pytest.raises(ConfigError):
        s.relabel(old.event_id, "feasible")


def test_filters_and_orders_rebuild_the_queue(catalog):
    s = session(catalog)
    s.label("feasible")
    s.set_filter(CandidateFilter(label="feasible"))
    assert len(s.queue) == 1
    s.set_filter(CandidateFilter())
    s.set_order("score")
    assert s.selected == int(np.argmax(s.grasps.scores))


def test_rate_and_progress(catalog):
    s = session(catalog)
    for _ in range(3):
        s.label("feasible")
    assert s.rate_per_hour() == 0.0  # three labels say nothing about an hour's work
    p = progress_summary(catalog, catalog.book, 100, s)
    assert p.total_labelled == 3 and p.operators == {"ana": 3}
    assert p.scenes[0].labelled == 3 and p.scenes[0].candidates == 12 and p.scenes[1].candidates is None
    assert p.hours_left() is None and p.session_labels == 3
    s.label_times.clear()
    s.label_times.extend(1000.0 + 10.0 * k for k in range(RATE_MIN_LABELS - 1))  # 19 labels over 180 s
    assert s.rate_per_hour() == 0.0
    s.label_times.append(1000.0 + 10.0 * (RATE_MIN_LABELS - 1))  # the 20th, 190 s after the first
    assert s.rate_per_hour() == pytest.approx(3600.0 * (RATE_MIN_LABELS - 1) / 190.0)
    s.label_times.clear()
    s.label_times.extend(1000.0 + k for k in range(RATE_MIN_LABELS))  # 20 labels in 19 s: a burst
    assert s.rate_per_hour() == 0.0
    s.label_times.clear()
    s.label_times.extend(1000.0 + 10.0 * k for k in range(RATE_MIN_LABELS))
    p = progress_summary(catalog, catalog.book, 100, s)
    assert p.hours_left() is not None


def test_this_session_counts_decisions_not_events(catalog):
    s = session(catalog)
    first = s.label("feasible")
    s.label("skip")
    s.relabel(first.event_id, "infeasible")  # the same candidate: one decision
    s.next()
    s.label("feasible")
    s.undo()  # gone, and its candidate selected again
    s.label("feasible")
    assert len(s.written) == 4  # events: feasible, skip, infeasible, feasible (the undone one popped)
    assert s.decisions() == Decisions(labels=2, skips=1)
    p = progress_summary(catalog, catalog.book, 100, s)
    assert (p.session_labels, p.session_skips) == (2, 1)
    assert (p.operators, p.skips) == ({"ana": 2}, {"ana": 1})


def test_the_recent_list_holds_only_current_labels(catalog):
    s = session(catalog)
    first = s.label("feasible")
    s.label("skip")
    s.select(first.index)
    s.label("infeasible")  # labels the first candidate again: its earlier decision is superseded
    assert [d.label for d in s.recent] == ["infeasible", "skip"]
    assert len({d.candidate_id for d in s.recent}) == len(s.recent)


def test_progress_survives_the_cache_dropping_a_scene(catalog):
    s = session(catalog)
    s.label("feasible")
    catalog.get(1), catalog.get(2)  # cache of two: scene 0 is dropped
    assert not catalog.is_loaded(0)
    assert progress_summary(catalog, catalog.book, 10).scenes[0].labelled == 1


def test_refresh_from_the_database_matches_the_live_state(catalog):
    ana, ben = session(catalog, "ana"), session(catalog, "ben", skip_labelled_by="me")
    ana.label("feasible")
    ana.label("skip")
    ben.label("infeasible")
    ana.undo()
    live = ana.labels
    fresh = catalog.book.refresh(ana.grasps.scene_id)
    assert np.array_equal(live.codes, fresh.codes)
    assert np.array_equal(live.operators, fresh.operators)
    assert set(fresh.by_operator) == {"ana", "ben"}


def test_operator_names_are_checked():
    assert check_operator("  Ana B. ") == "Ana B."
    for bad in ("", "a;drop", "x" * 65):
        with pytest.raises(BinpickError):
            check_operator(bad)


def test_a_bad_scene_file_is_reported_and_remembered(catalog, tmp_path):
    bad = tmp_path / "broken.tiff"
    bad.write_bytes(b"not a tiff")
    from store.read import read_scene

    cat = SceneCatalog(
        [SceneEntry("broken", path=bad)], read_scene, box_candidates, catalog.scorer, GRIPPER, catalog.book
    )
    with pytest.raises(BinpickError, match=r"broken\.tiff"):
        cat.get(0)
    assert "broken.tiff" in cat.errors[0]
