"""The approach representation stored with a model: crop-orthographic (the paper's eqs. 6-9) and
the version-1 perspective dot of older checkpoints, read as they were."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.approach import (
    CROP_ORTHOGRAPHIC,
    PERSPECTIVE,
    ApproachConfig,
    approach_dot_in_crop,
    lift_orthographic_dot,
    orthographic_dot,
)
from model.checkpoint import load_checkpoint
from model.crops import CropConfig, crop_affines, image_px_per_crop_px
from model.inference import load_model
from store.errors import ConfigError
from tests.model.synthetic import camera

V1_MODEL = Path(__file__).resolve().parents[2] / "models" / "v1"
S = 48
L = 0.1
CONFIG = ApproachConfig.for_crop(S, L, max_tilt_deg=60.0)


def _closing(psi: float, lift: float) -> np.ndarray:
    return np.array([math.cos(psi) * math.cos(lift), math.sin(psi) * math.cos(lift), math.sin(lift)])


def _vector(closing: np.ndarray, angle: float) -> np.ndarray:
    """v of length L on the plane perpendicular to ``closing``, its approach ``angle`` from the least tilted one."""
    a0 = np.array([0.0, 0.0, 1.0]) - closing[2] * closing
    a0 /= np.linalg.norm(a0)
    b = np.cross(closing, a0)
    return -L * (math.cos(angle) * a0 + math.sin(angle) * b)


def _tilt_deg(v: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(-v[:, 2] / np.linalg.norm(v, axis=1), -1, 1)))


def test_the_scale_keeps_every_tilt_up_to_the_maximum_inside_the_crop():
    assert CONFIG.representation == CROP_ORTHOGRAPHIC and CONFIG.version == 2
    psi = np.linspace(-math.pi / 2, math.pi / 2, 7, endpoint=False)
    for p in psi:
        c = _closing(p, 0.0)
        v = np.stack([_vector(c, a) for a in (-math.radians(60), 0.0, math.radians(60))])
        dot = orthographic_dot(v, np.full(3, p), CONFIG, S)
        assert np.all((dot >= 0) & (dot <= S - 1))
        assert np.allclose(dot[1], (S - 1) / 2)  # straight down: the crop centre (23.5, 23.5)
        assert np.linalg.norm(dot[0] - (S - 1) / 2) == pytest.approx((S - 1) / 2 - 1.5)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-math.pi / 2, math.pi / 2),
    st.floats(-0.35, 0.35),
    st.floats(-math.radians(59), math.radians(59)),
    st.floats(0, 1279),
    st.floats(0, 1023),
    st.floats(0.3, 1.2),
)
def test_dot_to_vector_to_dot_round_trips_anywhere_in_the_image(psi, lift, angle, u, v_px, z):
    closing = _closing(psi, lift)
    v = _vector(closing, angle)[None]
    if _tilt_deg(v)[0] > 60:  # beyond the maximum (a stroke far out of the plane): clamped, not round-tripped
        return
    psi_arr = np.array([psi])
    dot = orthographic_dot(v, psi_arr, CONFIG, S)
    back = lift_orthographic_dot(dot, psi_arr, closing[None], CONFIG, S, L)
    np.testing.assert_allclose(back, v, atol=1e-9)
    np.testing.assert_allclose(orthographic_dot(back, psi_arr, CONFIG, S), dot, atol=1e-7)
    del u, v_px, z  # the grasp's place in the image does not enter: see the next test


def test_the_same_local_geometry_gives_the_same_dot_at_the_centre_and_at_the_corner():
    cam = camera(1280, 1024, 1474.0)
    z = 0.6
    centre_uv = np.array([[cam.cx, cam.cy], [5.0, 5.0]])  # the optical centre and the top-left corner
    P = cam.lift(centre_uv, np.full(2, z))
    psi = np.full(2, 0.3)
    closing = np.repeat(_closing(0.3, 0.0)[None], 2, axis=0)
    v = np.repeat(_vector(closing[0], math.radians(25))[None], 2, axis=0)
    ortho = orthographic_dot(v, psi, CONFIG, S)
    np.testing.assert_allclose(ortho[0], ortho[1], atol=1e-12)
    back = lift_orthographic_dot(ortho, psi, closing, CONFIG, S, L)
    np.testing.assert_allclose(back[0], back[1], atol=1e-12)
    # the version-1 perspective dot of the same two grasps is where the grasp sits in the image
    scale = image_px_per_crop_px(cam, P[:, 2], CropConfig(size_px=S, extent=0.12))
    image_to_crop, _ = crop_affines(centre_uv, psi, scale, S)
    perspective = approach_dot_in_crop(v, P, cam, image_to_crop)
    assert np.linalg.norm(perspective[0] - perspective[1]) > 5.0


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-60, 110),
    st.floats(-60, 110),
    st.floats(-math.pi / 2, math.pi / 2),
    st.floats(-math.pi / 2, math.pi / 2),
    st.floats(-1.2, 1.2),
)
def test_the_lift_never_returns_an_approach_from_behind_the_surface(du, dv, psi, closing_psi, lift):
    closing = _closing(closing_psi, lift)[None]
    v = lift_orthographic_dot(np.array([[du, dv]]), np.array([psi]), closing, CONFIG, S, L)
    assert np.linalg.norm(v) == pytest.approx(L)
    assert abs(float(v[0] @ closing[0])) < 1e-9  # perpendicular to the stroke
    assert v[0, 2] < 0  # v points back at the camera: the gripper moves away from it, never from behind
    least = math.degrees(math.asin(min(1.0, abs(closing[0, 2]))))
    assert _tilt_deg(v)[0] <= max(60.0, least) + 1e-6


def test_checkpoints_without_the_field_read_as_the_perspective_dot_they_were_trained_with(tmp_path):
    meta = json.loads((V1_MODEL / "model.json").read_text())
    assert "approach" not in meta  # the earlier default, kept in models/v1/, predates the field
    model = load_model(V1_MODEL)
    assert model.approach == ApproachConfig() and model.approach.representation == PERSPECTIVE
    folder = tmp_path / "ortho"
    shutil.copytree(V1_MODEL, folder)
    meta["approach"] = CONFIG.to_dict()
    (folder / "model.json").write_text(json.dumps(meta))
    assert load_model(folder).approach == CONFIG
    assert load_checkpoint(folder).approach["representation"] == CROP_ORTHOGRAPHIC
    meta["approach"] = {**CONFIG.to_dict(), "version": 1}
    (folder / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="version 1 does not match"):
        load_model(folder)


def test_approach_config_round_trips_and_names_bad_fields():
    assert ApproachConfig.from_dict(CONFIG.to_dict()) == CONFIG
    assert ApproachConfig.from_dict(None) == ApproachConfig()
    with pytest.raises(ConfigError, match="representation"):
        ApproachConfig("sideways")
    with pytest.raises(ConfigError, match="px_per_m"):
        ApproachConfig(CROP_ORTHOGRAPHIC, px_per_m=None, max_tilt_deg=60.0)
    with pytest.raises(ConfigError, match="unknown"):
        ApproachConfig.from_dict({"representation": PERSPECTIVE, "scale": 2})


def test_each_committed_model_lifts_its_dots_as_it_was_trained():
    from model.approach import approach_from_crop_dot, decode_dots, heatmap_peaks
    from model.crops import extract_crops
    from model.inference import approach_for
    from model.sampling import SamplerConfig, sample_candidates
    from store.read import read_scene
    from tests.conftest import ROOT

    scene = read_scene(ROOT / "sample_scenes" / "tee-00000.tif")
    model = load_model(V1_MODEL)  # version 1: through the camera
    gripper = model.gripper
    assert gripper is not None
    candidates = sample_candidates(scene, gripper, SamplerConfig(max_candidates=8))
    approach = approach_for(model, scene, candidates, np.arange(len(candidates)), gripper)
    crops = extract_crops(scene, candidates, model.crop)
    dots = heatmap_peaks(model.heatmaps(crops.images))
    v1 = approach_from_crop_dot(
        dots, crops.crop_to_image, candidates.center_m.astype(np.float64), candidates.closing_m, scene.camera, 0.1
    )
    np.testing.assert_array_equal(approach.vector_m, v1)
    ortho = lift_orthographic_dot(dots, candidates.angle_rad, candidates.closing_m, CONFIG, S, 0.1)
    assert not np.allclose(ortho, v1, atol=1e-3)  # the representations differ: the dispatch matters
    default = load_model()  # version 2: crop-orthographic
    assert default.approach.representation == CROP_ORTHOGRAPHIC
    ours = approach_for(default, scene, candidates, np.arange(len(candidates)), gripper)
    crops2 = extract_crops(scene, candidates, default.crop)
    dots2 = decode_dots(default.heatmaps(crops2.images), default.approach.decode)
    expected = lift_orthographic_dot(dots2, candidates.angle_rad, candidates.closing_m, default.approach, S, 0.1)
    np.testing.assert_allclose(ours.vector_m, expected)
