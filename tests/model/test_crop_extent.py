"""The crop-extent rule has one definition (:mod:`model.crops`): training crops span twice the
gripper's largest opening, the app's crops without a model 1.5 times."""

from __future__ import annotations

from model.crops import APP_CROP_MARGIN, TRAINING_CROP_MARGIN, CropConfig, gripper_crop_extent


def test_training_crops_span_twice_the_opening_and_the_apps_one_and_a_half_times():
    assert (TRAINING_CROP_MARGIN, APP_CROP_MARGIN) == (2.0, 1.5)
    assert gripper_crop_extent(0.06) == 2.0 * 0.06
    assert CropConfig.for_gripper(0.06).extent == 1.5 * 0.06
    assert CropConfig.for_gripper(0.06, size_px=48, margin=TRAINING_CROP_MARGIN) == CropConfig(
        size_px=48, extent=gripper_crop_extent(0.06)
    )
