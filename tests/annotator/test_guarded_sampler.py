"""The app's sampler hands a synthetic heap's height (from its sidecar) to the guards."""

from __future__ import annotations

import shutil
from pathlib import Path

from annotator.factory import make_sampler
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.guards import GuardConfig
from store.read import read_scene
from store.synthetic import SYNTHETIC_HEAP_HEIGHT_M

SAMPLE_SCENES = Path(__file__).resolve().parents[2] / "sample_scenes"


def test_the_app_samples_a_synthetic_heap_up_to_its_height_and_a_real_scene_up_to_the_opening(tmp_path):
    gripper = Gripper.load(default_gripper_file())
    for name in ("flange-00000.tif", "flange-00000_calib.json", "flange-00000_left.png"):  # no sidecar
        shutil.copy(SAMPLE_SCENES / name, tmp_path / name)
    seen: list[str] = []
    sampler = make_sampler(gripper, warn=seen.append)
    synthetic, report = sampler.sample_with_report(read_scene(SAMPLE_SCENES / "flange-00000.tif"))
    _, real = sampler.sample_with_report(read_scene(tmp_path / "flange-00000.tif"))
    assert report.height_range_m is not None and report.height_range_m[1] == SYNTHETIC_HEAP_HEIGHT_M
    assert synthetic.sampler["guards"]["config"]["max_height_m"] == SYNTHETIC_HEAP_HEIGHT_M
    assert real.height_range_m is not None and real.height_range_m[1] == gripper.opening_max_m
    assert sampler.guards == GuardConfig() and len(seen) == 2  # its own configuration is left as given
    _, flagged = make_sampler(gripper, guards=GuardConfig(max_height_m=0.05)).sample_with_report(
        read_scene(SAMPLE_SCENES / "flange-00000.tif")
    )
    assert flagged.height_range_m is not None and flagged.height_range_m[1] == 0.05  # --guards.max-height-m wins
