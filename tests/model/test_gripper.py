"""The gripper file is validated at the boundary, with errors that name the field."""

from __future__ import annotations

import math

import pytest

from model.gripper import Gripper
from model.grippers import default_gripper_file
from store.errors import ConfigError, NotFoundError

SAMPLE = default_gripper_file()


def test_sample_gripper_loads_and_overrides_are_validated():
    g = Gripper.load(SAMPLE)
    assert g.opening_min_m < g.opening_max_m
    assert math.isclose(g.friction_half_angle_rad, math.atan(g.mu))
    assert g.with_overrides(mu=0.3, opening_max_m=None).mu == 0.3
    with pytest.raises(ConfigError, match="opening_min_m"):
        g.with_overrides(opening_min_m=0.5)


def test_json_round_trip(tmp_path):
    g = Gripper.load(SAMPLE)
    path = tmp_path / "g.json"
    import json

    path.write_text(json.dumps(g.to_dict()))
    assert Gripper.load(path) == g


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[gripper]\nname='x'\n", "missing gripper field"),
        (
            "name='x'\nopening_min_m=0.01\nopening_max_m=0.05\nfinger_width_m=0.01\nfinger_depth_m=0.02\n"
            "finger_thickness_m=0.005\npalm_width_m=0.08\nmu='high'\napproach_length_m=0.1\n",
            "mu must be a number",
        ),
        ("name='x'\nwat=1\n", "unknown gripper field"),
        ("this is = not toml [", "not a valid gripper file"),
    ],
)
def test_bad_gripper_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "g.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        Gripper.load(path)


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(NotFoundError, match=r"nope\.toml"):
        Gripper.load(tmp_path / "nope.toml")
