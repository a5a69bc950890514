"""The app's sampler hands a synthetic heap's height (from its sidecar) to the guards; the shared
sampling configuration (:class:`annotator.factory.SceneSampling`) gives the app's candidate ids."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from annotator.factory import SceneSampling, make_sampler
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.guards import GuardConfig
from model.sampling import RegionOfInterest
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


def test_the_shared_sampling_gives_the_apps_ids_and_says_when_flags_give_others():
    gripper = Gripper.load(default_gripper_file())
    scene = read_scene(SAMPLE_SCENES / "channel-00000.tif")
    app = make_sampler(gripper)(scene).ids
    assert SceneSampling.from_flags().gives_the_apps_ids()
    np.testing.assert_array_equal(SceneSampling.from_flags().sampler(gripper)(scene).ids, app)
    fewer = SceneSampling.from_flags(max_candidates=40)
    best = fewer.sampler(gripper)(scene).ids
    assert fewer.gives_the_apps_ids() and set(best) < set(app)  # the app's best
    assert SceneSampling.from_flags(guards=GuardConfig(max_tilt_deg=20.0)).gives_the_apps_ids()  # approaches only
    for other in (
        SceneSampling.from_flags(depth_max_m=0.7),
        SceneSampling.from_flags(max_candidates=5000),
        SceneSampling.from_flags(guards=GuardConfig(enabled=False)),
        SceneSampling.from_flags(roi=RegionOfInterest(box_min_m=(-1, -1, 0), box_max_m=(1, 1, 2))),
    ):
        assert not other.gives_the_apps_ids()
