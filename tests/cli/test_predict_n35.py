"""``binpick predict`` on the real Ensenso N35 capture: the guards keep the top 5 on the heap.

The parts' outlines are polygons drawn on the capture's rectified left image (the scene's
intensity; depth is registered to it): the T-pipe fitting in the left bin, the plastic spheres
and the T-pipe fittings in the right bin. The calibration plate and the bins are no parts.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from cli.predict import PredictArgs, predict
from model.guards import GuardConfig, GuardReport, SupportPlane, in_working_volume
from tests.conftest import ENSENSO_ZIP

pytestmark = [pytest.mark.real_data, pytest.mark.slow]


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, n: int = 40) -> list[tuple[float, float]]:
    return [(cx + r * math.cos(a), cy + r * math.sin(a)) for a in np.linspace(a0, a1, n)]


#: (u, v) pixel polygons of the parts' visible outlines (the plate hides parts of the spheres)
PARTS = {
    "tee_left": [(338, 384), (365, 386), (362, 440), (358, 472), (382, 478), (382, 505), (345, 508), (338, 580),
                 (318, 585), (290, 578), (295, 545), (312, 470), (330, 420)],
    "sphere_top": _arc(760, 187, 80, math.pi + 0.1, 2 * math.pi - 0.1),
    "sphere_right": _arc(887, 335, 80, -1.88, 1.88),
    "sphere_low": _arc(953, 560, 85, 0, 2 * math.pi),
    "sphere_bottom": _arc(805, 640, 78, -0.05, math.pi + 0.05),
    "tee_bottom": [(785, 695), (995, 695), (995, 742), (785, 742)],
    "tee_bottom_stem": [(878, 612), (912, 612), (912, 700), (878, 700)],
    "tee_diag": [(965, 330), (1022, 345), (1010, 380), (960, 420), (900, 480), (870, 470), (880, 440), (950, 370)],
}  # fmt: skip
#: the floors of both bins (README)
BINS = ["175,125 535,125 535,735 175,735", "690,125 1030,125 1030,730 690,730"]


def _on_part(uv: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    for polygon in PARTS.values():
        cv2.fillPoly(mask, [np.round(np.asarray(polygon)).astype(np.int32)], 1)
    mask = cv2.dilate(mask, np.ones((5, 5), np.uint8))  # a grasp centre on the outline is on the part
    u = np.clip(np.rint(uv[:, 0]).astype(int), 0, shape[1] - 1)
    v = np.clip(np.rint(uv[:, 1]).astype(int), 0, shape[0] - 1)
    return mask[v, u].astype(bool)


def _report(guards: dict) -> GuardReport:
    s = guards["support"]
    plane = SupportPlane(tuple(s["normal"]), s["offset_m"], s["inliers"], s["behind"], tuple(s["depth_m"]))
    return GuardReport(
        enabled=True,
        depth_range_m=tuple(guards["depth_range_m"]),
        support=plane,
        height_range_m=tuple(guards["height_range_m"]),
    )


@pytest.fixture(scope="module")
def in_bins() -> dict:
    args = PredictArgs(path=ENSENSO_ZIP, top=5)
    args.roi.roi_polygon = list(BINS)
    return predict(args)


def test_top5_in_the_bins_lie_in_the_working_volume_upright_and_mostly_on_parts(in_bins):
    guards = in_bins["guards"]
    assert guards["enabled"] and guards["range_source"] == "estimated"
    lo, hi = guards["depth_range_m"]
    assert 0.51 < lo < 0.56 and 0.6 < hi < 0.65  # the floors; not the plate (0.506 m) nor outliers at 2-4 m
    grasps = in_bins["grasps"]
    assert len(grasps) == 5
    centers = np.array([g["center_m"] for g in grasps])
    assert in_working_volume(_report(guards), centers).all()
    assert all(g["tilt_deg"] <= GuardConfig().max_tilt_deg + 1e-6 for g in grasps)
    on_part = _on_part(np.array([g["center_uv"] for g in grasps]), (1024, 1280))
    assert on_part.sum() >= 3, [g["center_uv"] for g in grasps]


def test_without_a_region_no_grasp_is_on_a_stereo_outlier_or_tilted_beyond_the_limit():
    result = predict(PredictArgs(path=ENSENSO_ZIP, top=5))
    guards = result["guards"]
    assert guards["dropped"]["on_support"] > 0  # the floor's edges and seams
    centers = np.array([g["center_m"] for g in result["grasps"]])
    assert len(centers) == 5 and in_working_volume(_report(guards), centers).all()
    assert centers[:, 2].max() < 0.65  # before the guards two of the five lay 2.6-3.7 m away
    assert all(g["tilt_deg"] <= GuardConfig().max_tilt_deg + 1e-6 for g in result["grasps"])
