"""Grasp rectangles: Candidates <-> rectangles <-> Cornell vertices, and the Cornell file."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.rectangles import (
    GraspRectangles,
    candidates_from_rectangles,
    read_cornell,
    rectangles_from_candidates,
    rectangles_from_cornell,
    rectangles_to_cornell,
    wrap_angle,
    write_cornell,
)
from store.errors import SceneFormatError
from tests.conftest import CORNELL_RECTS, require_real
from tests.model.synthetic import camera

CAM = camera()


def _random_rects(rng: np.random.Generator, n: int) -> GraspRectangles:
    uv = rng.uniform([0, 0], [640, 480], (n, 2))
    return GraspRectangles(
        center_uv=uv,
        center_m=CAM.lift(uv, rng.uniform(0.3, 1.0, n)),
        angle_rad=wrap_angle(rng.uniform(-4, 4, n)),
        width_px=rng.uniform(5, 80, n),
        finger_px=rng.uniform(2, 30, n),
    )


def _assert_same(a: GraspRectangles, b: GraspRectangles, atol: float) -> None:
    for name in ("center_uv", "center_m", "width_px", "finger_px"):
        assert np.allclose(getattr(a, name), getattr(b, name), atol=atol), name
    assert np.allclose(np.sin(2 * (a.angle_rad - b.angle_rad)), 0.0, atol=atol)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_rectangles_candidates_rectangles_round_trip(seed):
    rects = _random_rects(np.random.default_rng(seed), 20)
    cands = candidates_from_rectangles(rects, CAM, "scene")
    _assert_same(rectangles_from_candidates(cands), rects, atol=1e-3)  # float32 storage
    assert np.all((cands.angle_rad >= -np.pi / 2) & (cands.angle_rad < np.pi / 2))
    again = candidates_from_rectangles(rects, CAM, "scene")
    assert np.array_equal(again.ids, cands.ids)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_cornell_vertices_round_trip(seed):
    rects = _random_rects(np.random.default_rng(seed), 20)
    vertices = rectangles_to_cornell(rects)
    back = rectangles_from_cornell(vertices, CAM, rects.center_m[:, 2])
    _assert_same(back, rects, atol=1e-9)
    assert np.allclose(rectangles_to_cornell(back), vertices, atol=1e-9)
    w = np.linalg.norm(vertices[:, 1] - vertices[:, 0], axis=1)
    assert np.allclose(w, rects.width_px)  # edge 0 -> 1 is the closing direction


def test_contacts_of_a_candidate_lie_on_the_closing_edge_midline():
    rects = _random_rects(np.random.default_rng(0), 5)
    cands = candidates_from_rectangles(rects, CAM, "s")
    vertices = rectangles_to_cornell(rects)
    mid_01_23 = np.stack([(vertices[:, 0] + vertices[:, 3]) / 2, (vertices[:, 1] + vertices[:, 2]) / 2], axis=1)
    assert np.allclose(cands.contacts_uv, mid_01_23, atol=1e-3)


def test_cornell_file_round_trip(tmp_path):
    rects = _random_rects(np.random.default_rng(5), 7)
    path = tmp_path / "r.txt"
    write_cornell(path, rectangles_to_cornell(rects))
    assert np.allclose(read_cornell(path), rectangles_to_cornell(rects), atol=1e-4)


def test_bad_cornell_files_name_the_file_and_line(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("1 2\n3 4\n5 x\n7 8\n")
    with pytest.raises(SceneFormatError, match=r"bad\.txt:3"):
        read_cornell(path)
    path.write_text("1 2\n3 4\n")
    with pytest.raises(SceneFormatError, match="multiple of 4"):
        read_cornell(path)
    path.write_text("1 2\n3 4\n5 6\n7 8\nNaN NaN\n1 1\n2 2\n3 3\n")
    assert read_cornell(path).shape == (1, 4, 2)


@pytest.mark.real_data
def test_real_cornell_rectangles_are_rectangles():
    vertices = read_cornell(require_real(CORNELL_RECTS))
    assert len(vertices) >= 3
    rects = rectangles_from_cornell(vertices, CAM, np.full(len(vertices), 0.7))
    assert np.all((rects.width_px > 20) & (rects.width_px < 120))
    rebuilt = rectangles_to_cornell(rects)
    # the hand-drawn quadrilaterals are rectangles to within about a pixel (vertex order may be 2 apart)
    err = np.minimum(
        np.abs(rebuilt - vertices).max(axis=(1, 2)), np.abs(rebuilt[:, [2, 3, 0, 1]] - vertices).max(axis=(1, 2))
    )
    assert np.all(err < 1.5)
