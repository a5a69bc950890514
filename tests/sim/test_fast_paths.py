"""The simulator's fast paths (issue 30) give exactly what the straightforward computations give.

Each fast path is pinned against a plain re-statement of the computation it replaced: the heap
grid's owners and dilation, the float32 voxel lookups, the masked re-renders (rays cast only
where a part may be) and the batched collision sweep of the ground-truth judgement.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from sim.occupancy import FREE, SHARED_VOXEL, HeapGrid, ObjectGrid, _cell_owners, _dilate_labels
from sim.render import SceneGeometry, lift_pixels, pixel_rays, render_ground_truth, simulate_stereo, stereo_visible
from sim.render_reuse import cast_pixels, instance_footprint, reused_stereo_terms
from store.camera import pixel_grid


def _dilate_pairwise(labels: np.ndarray) -> np.ndarray:
    """The dilation as first written: three separable passes, each neighbour merged in turn."""
    out = labels
    for axis in range(3):
        grown = out.copy()
        for src, dst in ((slice(1, None), slice(0, -1)), (slice(0, -1), slice(1, None))):
            s, d = [slice(None)] * 3, [slice(None)] * 3
            s[axis], d[axis] = src, dst
            neighbour, mine = out[tuple(s)], grown[tuple(d)]
            grown[tuple(d)] = np.where(
                neighbour == FREE,
                mine,
                np.where((mine == FREE) | (mine == neighbour), neighbour, np.int8(SHARED_VOXEL)),
            )
        out = grown
    return out


def test_heap_grid_dilation_is_the_pairwise_merge():
    rng = np.random.default_rng(0)
    values = np.array([0, 1, 2, 5, 126, 127], np.int8)
    for _ in range(200):
        shape = tuple(int(n) for n in rng.integers(1, 9, 3))
        grid = np.full(shape, FREE, np.int8)
        filled = rng.random(shape) < rng.random()
        grid[filled] = rng.choice(values, int(filled.sum()))
        fast, plain = _dilate_labels(grid), _dilate_pairwise(grid)
        assert fast.dtype == plain.dtype == np.int8
        np.testing.assert_array_equal(fast, plain)


def test_cell_owners_are_the_unique_pairs_rule():
    rng = np.random.default_rng(1)
    for _ in range(200):
        count, size = int(rng.integers(1, 6)), int(rng.integers(0, 60))
        flat, owner = rng.integers(0, 40, size), rng.integers(0, count, size)
        pairs = np.unique(np.stack([flat, owner], axis=1), axis=0) if size else np.zeros((0, 2), np.int64)
        cells, first, counts = np.unique(pairs[:, 0], return_index=True, return_counts=True)
        values = np.where(counts > 1, SHARED_VOXEL, pairs[first, 1]).astype(np.int8)
        got_cells, got_values = _cell_owners(flat, owner, count)
        np.testing.assert_array_equal(got_cells, cells)
        np.testing.assert_array_equal(got_values, values)
        assert got_values.dtype == np.int8


def _index_int64(points_t: np.ndarray, origin: np.ndarray, voxel_m: float, shape: tuple[int, ...]):
    """The voxel index as first written: rounded, cast to int64, bounded, clipped."""
    inv = np.float32(1.0 / voxel_m)
    index = np.zeros(points_t.shape[:-2] + points_t.shape[-1:], np.int64)
    inside = np.ones(index.shape, bool)
    with np.errstate(invalid="ignore"):
        for axis in range(3):
            i = np.rint((points_t[..., axis, :] - np.float32(origin[axis])) * inv).astype(np.int64)
            inside &= (i >= 0) & (i < shape[axis])
            index = index * shape[axis] + np.clip(i, 0, shape[axis] - 1)
    return index, inside


def test_voxel_lookups_in_float32_find_the_int64_voxels():
    rng = np.random.default_rng(2)
    shape, origin, voxel = (40, 30, 20), np.array([-0.04, -0.03, -0.02]), 0.002
    labels = rng.integers(-1, 128, shape).astype(np.int8)
    grid = HeapGrid(labels, origin, voxel, -0.01)
    solid = ObjectGrid(rng.random(shape) < 0.3, origin, voxel, np.zeros((0, 3)))
    points = rng.uniform(-0.06, 0.06, (50, 2, 3, 300)).astype(np.float32)
    points[0, 0, 0, :5] = [np.nan, np.inf, -np.inf, 1e30, -1e30]
    points[1, 1, 2, :3] = [np.nan, 1e20, -0.0]
    with np.errstate(invalid="ignore"):
        got_labels, got_hits = grid.lookup_t(points), solid.hits_t(points)
    index, inside = _index_int64(points, origin, voxel, shape)
    plain = np.where(points[..., 2, :] < -0.01, np.int8(126), np.where(inside, labels.reshape(-1)[index], FREE))
    np.testing.assert_array_equal(got_labels, plain.astype(np.int8))
    np.testing.assert_array_equal(got_hits, inside & solid.occupied.reshape(-1)[index])


@pytest.fixture(scope="module")
def geometry(tee_scene) -> SceneGeometry:
    gt = tee_scene.gt
    return SceneGeometry.from_poses(gt.mesh, gt.T_camera_object, gt.bin_mesh_camera())


def _without_shortcuts(geometry: SceneGeometry) -> SceneGeometry:
    """The same scene with nothing known about where its parts are: every ray is cast."""
    plain = copy.copy(geometry)  # the same ray-casting scene
    plain.instance_boxes = None
    return plain


def test_masked_render_is_the_full_cast(tee_scene, geometry):
    camera = tee_scene.gt.camera.left
    full = geometry.cast_rays(pixel_rays(camera)["cast"])
    for _ in range(2):  # the bin's own render made, then reused
        masked = cast_pixels(geometry, camera)
        for a, b in zip(masked, full, strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
    footprint = instance_footprint(camera, geometry.instance_boxes)
    assert 0.02 < footprint.mean() < 0.9  # the shortcut saves rays, and the parts are in it


def test_masked_stereo_visibility_is_the_full_cast(tee_scene, geometry):
    config = tee_scene.gt.camera
    image = render_ground_truth(geometry, config.left)
    plain = _without_shortcuts(geometry)
    assert plain.instance_boxes is None
    image_plain = render_ground_truth(plain, config.left)
    for a, b in zip((image.depth, image.instance, image.normal), (image_plain.depth, image_plain.instance,
                                                                   image_plain.normal), strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b)
    for _ in range(2):  # the bin's own terms made, then reused
        assert reused_stereo_terms(geometry, config, image) is not None
        for a, b in zip(stereo_visible(geometry, config, image), stereo_visible(plain, config, image), strict=True):
            np.testing.assert_array_equal(a, b)
        fast = simulate_stereo(geometry, config, image, np.random.default_rng(5))
        slow = simulate_stereo(plain, config, image, np.random.default_rng(5))
        for key in ("depth", "valid", "points", "intensity"):
            np.testing.assert_array_equal(getattr(fast, key), getattr(slow, key))
        assert fast.reasons == slow.reasons
    assert reused_stereo_terms(plain, config, image) is None  # nothing known about the parts: all cast
    other = render_ground_truth(_without_shortcuts(geometry), config.left)
    moved = type(other)(other.depth + np.float32(0.001), other.instance, other.normal)
    assert reused_stereo_terms(geometry, config, moved) is None  # not this geometry's render: all cast


def test_pixel_rays_are_the_cameras_lift(tee_scene):
    camera = tee_scene.gt.camera.left
    uv = pixel_grid(camera.width, camera.height)
    direction = camera.lift(uv, np.ones(uv.shape[:2]))
    rays = pixel_rays(camera)
    np.testing.assert_array_equal(rays["cast"][..., 3:], direction.astype(np.float32))
    np.testing.assert_array_equal(rays["unit"], direction / np.linalg.norm(direction, axis=-1, keepdims=True))
    z = np.random.default_rng(3).uniform(0.5, 1.0, uv.shape[:2]).astype(np.float32)
    np.testing.assert_array_equal(lift_pixels(camera, z), camera.lift(uv, z))


def test_batched_judgement_is_the_per_candidate_one(tee_scene, gripper):
    """Labels and verdicts of a batch are each candidate's own (the heap lookup skipped where a
    gripper hits its own part changes nothing)."""
    from model.sampling import SamplerConfig, sample_candidates
    from sim.labels import LabelConfig, SceneLabeller

    synth = tee_scene
    labeller = SceneLabeller(synth.gt, gripper, LabelConfig(), rendered=(synth.geometry, synth.gt_image))
    candidates = sample_candidates(synth.scene, gripper, SamplerConfig(max_candidates=60))
    n = len(candidates)
    assert n >= 20
    L = gripper.approach_length_m
    rng = np.random.default_rng(4)
    v = rng.normal(size=(n, 3))
    v[:, 2] = -np.abs(v[:, 2]) - 1.0
    v = L * v / np.linalg.norm(v, axis=1, keepdims=True)
    batch = labeller.judge(candidates, v)
    labels = labeller.label(candidates)
    reasons = set(batch["reason"].tolist())
    assert len(reasons) >= 2, reasons
    for i in range(n):
        one = labeller.judge(candidates.subset(np.array([i])), v[i : i + 1])
        for key in ("success", "reason", "instance"):
            assert one[key][0] == batch[key][i], (i, key)
        single = labeller.label(candidates.subset(np.array([i])))
        for key in ("feasible", "reason", "feasible_4dof", "reason_4dof", "feasible_6dof", "instance"):
            assert getattr(single, key)[0] == getattr(labels, key)[i], (i, key)
        np.testing.assert_array_equal(single.approach_v[0], labels.approach_v[i])


def test_a_view_rendered_once_makes_no_background(tee_scene):
    """A synthetic scene of its own (its own camera pose) is cast in full; the second render of
    the same view makes the bin's background and reuses it from then on."""
    import sim.render_reuse as reuse

    gt = tee_scene.gt
    T_world_camera = gt.T_world_camera.copy()
    T_world_camera[0, 3] += 0.01  # a view no other test renders
    T_camera_world = np.linalg.inv(T_world_camera)
    T_camera_object = T_camera_world @ (gt.T_world_camera @ gt.T_camera_object)
    bin_mesh = gt.bin.mesh().apply_transform(T_camera_world)
    before = len(reuse._BACKGROUNDS)
    first = SceneGeometry.from_poses(gt.mesh, T_camera_object, bin_mesh)
    image = render_ground_truth(first, gt.camera.left)
    assert not first.reuse_background and len(reuse._BACKGROUNDS) == before
    again = SceneGeometry.from_poses(gt.mesh, T_camera_object, bin_mesh)
    image_again = render_ground_truth(again, gt.camera.left)
    assert again.reuse_background and len(reuse._BACKGROUNDS) in (before + 1, 1)
    np.testing.assert_array_equal(image.depth, image_again.depth)
    np.testing.assert_array_equal(image.normal, image_again.normal)
