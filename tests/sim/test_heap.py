"""Heaps settle in the bin, deterministically."""

from __future__ import annotations

import numpy as np
import pytest

from sim.bin import STANDARD_BIN, BinConfig
from sim.heap import HeapConfig, heap_mjcf, simulate_heap
from sim.parts import make_bracket
from store.errors import ConfigError

HEAP = HeapConfig(count_min=6, count_max=6)


def test_parts_come_to_rest_inside_the_bin():
    heap = simulate_heap(make_bracket(), STANDARD_BIN, HEAP, np.random.default_rng(1))
    assert heap.at_rest and heap.dropped == 6
    p = heap.T_world_object[:, :3, 3]
    assert len(p) == 6
    assert np.all(np.abs(p[:, 0]) < STANDARD_BIN.inner_length_m / 2)
    assert np.all(np.abs(p[:, 1]) < STANDARD_BIN.inner_width_m / 2)
    assert np.all(p[:, 2] > 0) and np.all(p[:, 2] < 0.15), "lying on the floor or on each other"
    R = heap.T_world_object[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)


def test_same_seed_same_heap_and_another_seed_another():
    part = make_bracket()
    a = simulate_heap(part, STANDARD_BIN, HEAP, np.random.default_rng(5))
    b = simulate_heap(part, STANDARD_BIN, HEAP, np.random.default_rng(5))
    c = simulate_heap(part, STANDARD_BIN, HEAP, np.random.default_rng(6))
    np.testing.assert_array_equal(a.T_world_object, b.T_world_object)
    assert not np.allclose(a.T_world_object[:, :3, 3], c.T_world_object[:, :3, 3])


def test_the_floor_slopes_down_to_the_middle():
    b = STANDARD_BIN
    assert b.floor_height(np.array([0.0, 0.0])) == 0.0
    assert b.floor_height(np.array([b.inner_length_m / 2, 0.0])) == pytest.approx(b.base_rise_m)
    assert "mesh" in heap_mjcf(make_bracket(), b, 2, HEAP)


def test_bad_configs_name_the_field():
    with pytest.raises(ConfigError, match="count_min"):
        HeapConfig(count_min=30, count_max=20)
    with pytest.raises(ConfigError, match="base_rise_m"):
        BinConfig(0.4, 0.3, 0.1, 0.01, 0.02, base_rise_m=0.2)


def test_after_a_pick_the_rest_settle_again_and_stay_in_the_bin():
    from sim.heap import settle_from

    part = make_bracket()
    heap = simulate_heap(part, STANDARD_BIN, HEAP, np.random.default_rng(3))
    top = int(np.argmax(heap.T_world_object[:, 2, 3]))
    rest = np.delete(heap.T_world_object, top, axis=0)
    again = settle_from(part, STANDARD_BIN, rest, HEAP)
    assert again.at_rest and len(again.T_world_object) == len(rest)
    moved = np.linalg.norm(again.T_world_object[:, :3, 3] - rest[:, :3, 3], axis=1)
    assert np.median(moved) < 0.01, "parts that lay still stay (nearly) where they were"


def test_a_shake_moves_the_parts_and_they_settle_again_in_the_bin():
    from sim.heap import settle_from, shake_velocities

    part = make_bracket()
    heap = simulate_heap(part, STANDARD_BIN, HEAP, np.random.default_rng(3))
    kick = shake_velocities(len(heap.T_world_object), np.random.default_rng(0), speed_m_s=0.6, spin_rad_s=6.0)
    assert kick.shape == (len(heap.T_world_object), 6) and np.all(kick[:, 2] > 0)  # every part thrown upwards
    np.testing.assert_allclose(np.linalg.norm(kick[:, :3], axis=1), 0.6)
    shaken = settle_from(part, STANDARD_BIN, heap.T_world_object, HEAP, velocity=kick)
    assert len(shaken.T_world_object) >= len(heap.T_world_object) - 1  # a shake, not an emptying
    kept = min(len(shaken.T_world_object), len(heap.T_world_object))
    moved = np.linalg.norm(shaken.T_world_object[:kept, :3, 3] - heap.T_world_object[:kept, :3, 3], axis=1)
    assert np.median(moved) > 0.01, "a shake rearranges the heap (a settle from rest does not: the test above)"
    assert np.all(shaken.T_world_object[:, 2, 3] < STANDARD_BIN.wall_height_m + 0.05)  # lying again, inside
