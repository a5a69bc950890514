"""Approach vectors: dot <-> vector round trips, the stroke constraint, poses and Euler angles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from model.approach import (
    approach_dot_in_crop,
    approach_from_crop_dot,
    approach_from_euler,
    closing_from_angle,
    euler_from_approach,
    four_dof_approach,
    four_dof_poses,
    gripper_poses,
    heatmap_peaks,
    lift_dot,
    project_approach,
)
from model.crops import crop_affines
from store.camera import PinholeCamera, TelecentricCamera

PINHOLE = PinholeCamera(1280, 1024, 1100.0, 1105.0, 640.3, 511.7)
TELECENTRIC = TelecentricCamera(800, 600, 0.0005, 400.0, 300.0)
L = 0.1

unit = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).map(np.array).filter(lambda a: np.linalg.norm(a) > 0.1)


def _perpendicular_vector(closing: np.ndarray, direction: np.ndarray, length: float) -> np.ndarray:
    c = closing / np.linalg.norm(closing)
    v = direction - direction @ c * c
    assume(np.linalg.norm(v) > 1e-3)
    return v / np.linalg.norm(v) * length


@settings(max_examples=200, deadline=None)
@given(
    p=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(0.3, 1.5)).map(np.array),
    closing=unit,
    direction=unit,
    telecentric=st.booleans(),
)
def test_projection_then_lifting_round_trips(p, closing, direction, telecentric):
    camera = TELECENTRIC if telecentric else PINHOLE
    v = _perpendicular_vector(closing, direction, L)
    tip = p + v
    view = np.array([0.0, 0.0, 1.0]) if telecentric else tip / np.linalg.norm(tip)
    assume(v @ view < -0.05 * L)  # the tip is the camera-side point of its ray on the sphere |Q - P| = L
    dot = project_approach(v[None], p[None], camera)
    back = lift_dot(dot, p[None], closing[None], camera, L)
    assert np.max(np.abs(back - v)) < 1e-6


@settings(max_examples=50, deadline=None)
@given(
    p=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(0.3, 1.5)).map(np.array),
    closing=unit,
    direction=unit,
    psi=st.floats(-np.pi, np.pi),
    scale=st.floats(0.3, 4.0),
)
def test_crop_dot_round_trips_through_the_crop_affine(p, closing, direction, psi, scale):
    v = _perpendicular_vector(closing, direction, L)
    tip = p + v
    assume(v @ (tip / np.linalg.norm(tip)) < -0.05 * L)
    i2c, c2i = crop_affines(PINHOLE.project(p)[None], np.array([psi]), np.array([scale]), 64)
    dot = approach_dot_in_crop(v[None], p[None], PINHOLE, i2c)
    back = approach_from_crop_dot(dot, c2i, p[None], closing[None], PINHOLE, L)
    assert np.max(np.abs(back - v)) < 1e-6


@pytest.mark.parametrize("camera", [PINHOLE, TELECENTRIC], ids=["pinhole", "telecentric"])
def test_every_lifted_vector_is_perpendicular_to_the_stroke_and_has_length_L(camera):
    rng = np.random.default_rng(0)
    n = 2000
    p = np.c_[rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(0.3, 1.2, n)]
    closing = rng.normal(size=(n, 3))
    dots = rng.uniform(-500, 1800, (n, 2))  # many far off the grasp: the ray misses the sphere
    dots[:10] = camera.project(p[:10])  # straight through the centre
    v = lift_dot(dots, p, closing, camera, L)
    c = closing / np.linalg.norm(closing, axis=1, keepdims=True)
    assert np.allclose(np.linalg.norm(v, axis=1), L, atol=1e-12)
    assert np.max(np.abs(np.sum(v * c, axis=1))) < 1e-12


def test_a_dot_on_the_centre_lifts_to_the_ray_back_to_the_camera():
    p = np.array([[0.05, -0.02, 0.6]])
    closing = np.array([[1.0, 0.0, 0.0]]) - (np.array([[1.0, 0.0, 0.0]]) @ p[0]) * p / (p @ p[0])  # ⊥ the ray
    v = lift_dot(PINHOLE.project(p), p, closing, PINHOLE, L)
    assert np.allclose(v, -p / np.linalg.norm(p) * L)
    v_tele = lift_dot(TELECENTRIC.project(p), p, np.array([[1.0, 0.0, 0.0]]), TELECENTRIC, L)
    assert np.allclose(v_tele, [[0.0, 0.0, -L]])


@settings(max_examples=200, deadline=None)
@given(
    psi=st.floats(-np.pi / 2, np.pi / 2),
    theta=st.floats(-1.5, 1.5),
    phi=st.floats(-1.5, 1.5),
)
def test_euler_conversion_round_trips(psi, theta, phi):
    v = approach_from_euler(np.array([psi]), np.array([theta]), np.array([phi]), L)
    assert np.linalg.norm(v) == pytest.approx(L)
    psi2, theta2, phi2 = euler_from_approach(v, np.array([-psi]))
    assert np.allclose([psi2[0], theta2[0], phi2[0]], [psi, theta, phi], atol=1e-9)
    assert np.allclose(approach_from_euler(psi2, theta2, phi2, L), v, atol=1e-12)


def test_euler_angles_of_the_4dof_approach_are_zero_and_a_perpendicular_tilt_has_no_theta():
    psi = np.array([0.4])
    _, theta, phi = euler_from_approach(four_dof_approach(1, L), psi)
    assert np.allclose([theta, phi], 0.0)
    closing = np.array([[np.cos(0.4), np.sin(0.4), 0.0]])
    axis = np.cross(closing[0], [0, 0, 1.0])
    tilted = np.array([np.cos(0.3) * np.array([0, 0, -L]) + np.sin(0.3) * L * axis])
    _, theta, phi = euler_from_approach(tilted, psi)
    assert theta[0] == pytest.approx(0.0, abs=1e-12) and abs(phi[0]) == pytest.approx(0.3)


def test_gripper_pose_axes():
    rng = np.random.default_rng(3)
    n = 100
    p = rng.normal(size=(n, 3))
    closing = rng.normal(size=(n, 3))
    v = lift_dot(rng.uniform(0, 1000, (n, 2)), np.c_[p[:, :2] * 0.1, np.full(n, 0.7)], closing, PINHOLE, L)
    T = gripper_poses(p, closing, v)
    R = T[:, :3, :3]
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, :, 2], -v / L)
    c = closing / np.linalg.norm(closing, axis=1, keepdims=True)
    assert np.allclose(R[:, :, 0], c)  # v is perpendicular to the closing direction
    assert np.allclose(T[:, :3, 3], p) and np.allclose(T[:, 3], [0, 0, 0, 1])


def test_four_dof_pose_approaches_along_the_view_axis():
    T = four_dof_poses(np.array([[0.0, 0.1, 0.5]]), closing_from_angle(np.array([np.pi / 6])))
    assert np.allclose(T[0, :3, 2], [0, 0, 1])
    assert np.allclose(T[0, :3, 0], [np.cos(np.pi / 6), np.sin(np.pi / 6), 0])


def test_heatmap_peak_finds_a_subpixel_blob():
    v, u = np.mgrid[0:32, 0:32]
    heat = np.exp(-((u - 20.3) ** 2 + (v - 7.6) ** 2) / 2.0)[None]
    assert np.allclose(heatmap_peaks(heat, refine=False), [[20, 8]])
    assert np.allclose(heatmap_peaks(heat[:, None]), [[20.3, 7.6]], atol=0.15)
    flat = np.zeros((1, 8, 8))
    assert np.allclose(heatmap_peaks(flat), [[0, 0]])
