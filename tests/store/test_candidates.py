"""Candidate ids are stable under resampling, contact order and scene; the struct validates shapes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from store.candidates import Candidates, candidate_ids, hex_to_id, id_to_hex

contacts = arrays(np.float64, st.tuples(st.integers(1, 30), st.just(2), st.just(2)), elements=st.floats(0, 1279))


@given(contacts)
def test_ids_ignore_contact_order_and_candidate_order(c):
    ids = candidate_ids("scene-a", c)
    assert np.array_equal(ids, candidate_ids("scene-a", c[:, ::-1]))
    perm = np.random.default_rng(0).permutation(len(c))
    assert np.array_equal(ids[perm], candidate_ids("scene-a", c[perm]))


def test_ids_differ_between_scenes_and_geometries():
    c = np.array([[[10.0, 20.0], [40.0, 20.0]], [[10.0, 20.0], [41.0, 20.0]]])
    a, b = candidate_ids("scene-a", c), candidate_ids("scene-b", c)
    assert a[0] != a[1]
    assert not np.any(a == b)


def test_ids_tolerate_sub_quantum_jitter():
    c = np.array([[[10.0, 20.0], [40.0, 20.0]]])
    assert candidate_ids("s", c)[0] == candidate_ids("s", c + 0.05)[0]


@given(st.integers(-(2**63), 2**63 - 1))
def test_hex_round_trip(value):
    text = id_to_hex(value)
    assert isinstance(text, str) and len(text) == 16
    assert hex_to_id(text) == value


def _some(n: int) -> Candidates:
    rng = np.random.default_rng(n)
    uv = rng.uniform(0, 100, (n, 2, 2)).astype(np.float32)
    f = np.float32
    return Candidates(
        ids=candidate_ids("s", uv),
        contacts_uv=uv,
        contacts_m=rng.uniform(0, 1, (n, 2, 3)).astype(f),
        center_uv=uv.mean(axis=1),
        center_m=rng.uniform(0, 1, (n, 3)).astype(f),
        angle_rad=np.zeros(n, f),
        width_m=np.ones(n, f),
        width_px=np.ones(n, f),
        finger_px=np.ones(n, f),
        quality=np.ones(n, f),
        scene_id="s",
    )


def test_subset_and_concatenate_keep_rows_together():
    c = _some(6)
    parts = [c.subset(slice(0, 2)), c.subset(np.arange(6) >= 2)]
    joined = Candidates.concatenate(parts)
    for name in Candidates.ARRAY_FIELDS:
        assert np.array_equal(getattr(joined, name), getattr(c, name))
    assert len(Candidates.empty("s")) == 0


def test_closing_direction_is_unit_and_points_from_contact_one_to_two():
    c = _some(5)
    d = c.closing_m
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", d, c.contacts_m[:, 1] - c.contacts_m[:, 0]) > 0)


def test_wrong_shape_names_the_field():
    c = _some(3)
    arrays_ = c.arrays()
    arrays_["center_m"] = arrays_["center_m"][:2]
    with pytest.raises(ValueError, match="center_m"):
        Candidates(**arrays_, scene_id="s")
