"""Sampling on the real Ensenso N35 capture: two black bins, T-fittings, spheres, a plate.

What the preview shows (``binpick sample ZIP --preview``): stereo depth covers columns 130-900
only (the rest of the right bin has none). Candidates lie on the sphere at the top of the right
bin (u 680-840, v 100-240), across the T-fitting in the left bin (u 270-360, v 380-590), on the
T-fitting at the bottom right, around the calibration plate's border and, without a region of
interest, on the bin rims between the bins (u 560-690) and on the left bin's inner wall.
The bins' floors, inside their walls, are the two pixel rectangles of ``BIN_INSIDES``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cli.main import main as binpick
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.sampling import RegionOfInterest, SamplerConfig, sample_candidates
from store.read import read_scene
from tests.conftest import ENSENSO_ZIP, require_real

pytestmark = pytest.mark.real_data

LEFT_BIN = ((175.0, 125.0), (535.0, 125.0), (535.0, 735.0), (175.0, 735.0))
RIGHT_BIN = ((690.0, 125.0), (1030.0, 125.0), (1030.0, 730.0), (690.0, 730.0))
BIN_INSIDES = (LEFT_BIN, RIGHT_BIN)


@pytest.fixture(scope="module")
def scene():
    return read_scene(require_real(ENSENSO_ZIP))


@pytest.fixture(scope="module")
def gripper():
    return Gripper.load(default_gripper_file())


def _inside(uv, rect):
    (u0, v0), _, (u1, v1), _ = rect
    return (uv[..., 0] >= u0) & (uv[..., 0] <= u1) & (uv[..., 1] >= v0) & (uv[..., 1] <= v1)


def test_binpick_sample_json_on_the_real_capture(capsys):
    assert binpick(["sample", str(require_real(ENSENSO_ZIP)), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["candidates"] >= 50
    assert out["on_valid_depth"]["centers"] >= 0.9 and out["on_valid_depth"]["contacts"] >= 0.9


def test_candidates_lie_on_the_sphere_and_the_t_fitting(scene, gripper):
    c = sample_candidates(scene, gripper, SamplerConfig())
    sphere = _inside(c.center_uv, ((680, 100), None, (845, 245), None))
    t_fitting = _inside(c.center_uv, ((265, 370), None, (365, 600), None))
    assert sphere.sum() >= 5 and t_fitting.sum() >= 5


def test_with_the_bins_insides_as_roi_no_contact_lies_on_a_wall(scene, gripper):
    everywhere = sample_candidates(scene, gripper, SamplerConfig())
    on_wall = ~(_inside(everywhere.contacts_uv, LEFT_BIN) | _inside(everywhere.contacts_uv, RIGHT_BIN))
    assert on_wall.any(axis=1).sum() >= 20  # without the ROI, many contacts are on the walls and rims
    roi = RegionOfInterest(polygons_uv=BIN_INSIDES)
    c = sample_candidates(scene, gripper, SamplerConfig(), roi)
    assert len(c) >= 50
    inside = _inside(c.contacts_uv, LEFT_BIN) | _inside(c.contacts_uv, RIGHT_BIN)
    assert inside.all()
    assert _inside(c.center_uv, ((265, 370), None, (365, 600), None)).sum() >= 5  # the T-fitting stays


def test_a_depth_range_drops_the_stereo_outliers(scene, gripper):
    c = sample_candidates(scene, gripper, SamplerConfig(depth_min_m=0.45, depth_max_m=0.7))
    assert len(c) >= 50
    assert np.all((c.contacts_m[..., 2] >= 0.45) & (c.contacts_m[..., 2] <= 0.7))
