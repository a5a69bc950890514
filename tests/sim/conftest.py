"""Fixtures of the sim tests: small synthetic scenes, made once per session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from model.gripper import Gripper
from model.grippers import default_gripper_file
from sim.bin import STANDARD_BIN
from sim.camera import ENSENSO_N35_150457
from sim.heap import HeapConfig
from sim.parts import make_channel, make_tee
from sim.synth import SynthScene, ViewConfig, make_scene

ROOT = Path(__file__).resolve().parents[2]

#: a small heap (fast to simulate) that still has parts touching and lying on each other
SMALL_HEAP = HeapConfig(count_min=8, count_max=8)


@pytest.fixture(scope="session")
def gripper() -> Gripper:
    return Gripper.load(default_gripper_file())


@pytest.fixture(scope="session")
def tee_scene() -> SynthScene:
    return make_scene(make_tee(), STANDARD_BIN, SMALL_HEAP, ENSENSO_N35_150457, ViewConfig(), seed=11, index=0)


@pytest.fixture(scope="session")
def channel_part():
    """A long, tall U-channel (150 x 50 x 25 mm): the geometry the label tests were built on."""
    return make_channel(length=0.150, height=0.025)


def pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """(4, 4) world pose: a translation and a rotation about the world z axis."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = (x, y, z)
    return T
