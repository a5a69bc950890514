"""Voxel occupancy for collision tests: one part in its object frame, and a whole heap in the bin.

Collision of a gripper with the scene is tested by looking up points sampled inside the gripper's
volume (spacing below the grid's smallest dilated feature) in these grids. Both grids are dilated
by one voxel, so a lookup errs on the side of "collides" by at most one voxel.

- :class:`ObjectGrid`: bool, the part's solid, object frame (the paper's "collision with the object
  itself in the object's local coordinate").
- :class:`HeapGrid`: int8 per voxel, world (bin) frame: -1 free, 0..125 the instance whose solid
  is there, :data:`BIN_VOXEL` the bin, its floor and the table, :data:`SHARED_VOXEL` where two or
  more solids meet (counts as a collision for every grasp).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from sim.bin import BinConfig
from store.open3d_import import open3d

FREE = -1
BIN_VOXEL = 126
SHARED_VOXEL = 127
MAX_INSTANCES = 126


def _dilate_bool(grid: np.ndarray) -> np.ndarray:
    """3x3x3 dilation by one voxel (three separable passes)."""
    out = grid.copy()
    for axis in range(3):
        shifted = out.copy()
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        shifted[tuple(lo)] |= out[tuple(hi)]
        shifted[tuple(hi)] |= out[tuple(lo)]
        out = shifted
    return out


@dataclass(frozen=True, eq=False)
class ObjectGrid:
    """The solid of a part. occupied: (X, Y, Z) bool, dilated by one voxel; origin: (3,) centre of
    voxel [0, 0, 0], object frame, metres; voxel_m: edge length; solid_points: (M, 3) centres of the
    undilated solid voxels (to place the part into a :class:`HeapGrid`)."""

    occupied: np.ndarray
    origin: np.ndarray
    voxel_m: float
    solid_points: np.ndarray

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, voxel_m: float) -> ObjectGrid:
        """Voxelise a watertight mesh (object frame) by open3d's inside test at voxel centres."""
        o3d = open3d()
        lo = mesh.bounds[0] - 2 * voxel_m
        shape = np.ceil((mesh.bounds[1] + 2 * voxel_m - lo) / voxel_m).astype(int) + 1
        idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1).reshape(-1, 3)
        centres = lo + idx * voxel_m
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32))
        )
        inside = scene.compute_occupancy(o3d.core.Tensor(centres.astype(np.float32)), nsamples=3).numpy() > 0.5
        solid = inside.reshape(tuple(shape))
        return cls(_dilate_bool(solid), lo, float(voxel_m), centres[inside])

    def hits(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) object-frame points -> (...) bool, True inside the (dilated) solid."""
        idx = np.rint((points - self.origin) / self.voxel_m).astype(np.int64)
        shape = np.array(self.occupied.shape)
        inside = np.all((idx >= 0) & (idx < shape), axis=-1)
        idx = np.where(inside[..., None], idx, 0)
        return inside & self.occupied[idx[..., 0], idx[..., 1], idx[..., 2]]

    def hits_t(self, points_t: np.ndarray) -> np.ndarray:
        """Like :meth:`hits` for points stored as (..., 3, M) (coordinates on axis -2) -> (..., M)."""
        index, inside = _flat_index(points_t, self.origin, self.voxel_m, self.occupied.shape)
        return inside & np.take(self.occupied.reshape(-1), index, mode="clip")


def _flat_index(
    points_t: np.ndarray, origin: np.ndarray, voxel_m: float, shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3, M) -> (flat voxel index (..., M), inside the grid (..., M)).

    The voxel coordinates are rounded in float32 (the points' own precision) and tested against the
    grid there: an integral float compares as its integer does, NaN and infinities fall outside.
    Outside the grid the index is some voxel's (look it up with ``mode="clip"``, then mask)."""
    inv = np.float32(1.0 / voxel_m)
    index = np.zeros(points_t.shape[:-2] + points_t.shape[-1:], np.intp)
    inside = np.ones(index.shape, bool)
    for axis in range(3):  # three coordinates
        f = points_t[..., axis, :] - np.float32(origin[axis])
        f *= inv
        np.rint(f, out=f)
        inside &= f >= 0
        inside &= f < shape[axis]
        np.clip(f, 0, shape[axis] - 1, out=f)
        index *= shape[axis]
        index += f.astype(np.intp)
    return index, inside


@dataclass(frozen=True, eq=False)
class HeapGrid:
    """Which solid fills each voxel of the bin's volume (world frame, metres).

    labels: (X, Y, Z) int8 (module docstring); origin: (3,) centre of voxel [0, 0, 0]; voxel_m;
    table_z: world height of the table top (below it everything counts as the bin).
    """

    labels: np.ndarray
    origin: np.ndarray
    voxel_m: float
    table_z: float

    @classmethod
    def build(
        cls, bin_config: BinConfig | None, object_grid: ObjectGrid, T_world_object: np.ndarray, voxel_m: float,
        margin_m: float = 0.06,
    ) -> HeapGrid:  # fmt: skip
        """Voxelise the bin (floor, walls, table) and every instance at its (N, 4, 4) pose.

        Without a bin (``bin_config`` None) the grid spans the instances only and nothing else is solid.
        """
        n = len(T_world_object)
        if n > MAX_INSTANCES:
            raise ValueError(f"HeapGrid: at most {MAX_INSTANCES} instances, got {n}")
        solid = object_grid.solid_points
        world = np.einsum("nij,mj->nmi", T_world_object[:, :3, :3], solid) + T_world_object[:, None, :3, 3]
        if bin_config is None:
            flat = world.reshape(-1, 3)
            lo = (flat.min(axis=0) if len(flat) else np.zeros(3)) - margin_m
            hi = (flat.max(axis=0) if len(flat) else np.zeros(3)) + margin_m
            table_z = -np.inf
        else:
            a = bin_config.inner_length_m / 2 + bin_config.wall_thickness_m + margin_m
            b = bin_config.inner_width_m / 2 + bin_config.wall_thickness_m + margin_m
            table_z = -bin_config.floor_thickness_m
            top = max(bin_config.wall_height_m, float(world[..., 2].max()) if n else 0.0) + margin_m
            lo, hi = np.array([-a, -b, table_z - 2 * voxel_m]), np.array([a, b, top])
        shape = np.ceil((hi - lo) / voxel_m).astype(int) + 1
        labels = np.full(tuple(shape), FREE, dtype=np.int8)
        if bin_config is not None:
            _fill_bin(labels, lo, voxel_m, bin_config)
        # the instances: voxels of one solid get its index, voxels of several get SHARED_VOXEL
        idx = np.rint((world - lo) / voxel_m).astype(np.int64).reshape(-1, 3)
        owner = np.repeat(np.arange(n), len(solid))
        ok = np.all((idx >= 0) & (idx < shape), axis=1)
        flat = np.ravel_multi_index(idx[ok].T, tuple(shape))
        cells, values = _cell_owners(flat, owner[ok], n)
        flat_labels = labels.reshape(-1)
        current = flat_labels[cells]
        flat_labels[cells] = np.where(current == FREE, values, SHARED_VOXEL)
        return cls(_dilate_labels(labels), lo, float(voxel_m), float(table_z))

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (...) int8 labels; outside the grid: free, or the bin below the table."""
        idx = np.rint((points - self.origin) / self.voxel_m).astype(np.int64)
        shape = np.array(self.labels.shape)
        inside = np.all((idx >= 0) & (idx < shape), axis=-1)
        idx = np.where(inside[..., None], idx, 0)
        out = np.where(inside, self.labels[idx[..., 0], idx[..., 1], idx[..., 2]], FREE).astype(np.int8)
        return np.where(points[..., 2] < self.table_z, np.int8(BIN_VOXEL), out)

    def lookup_t(self, points_t: np.ndarray) -> np.ndarray:
        """Like :meth:`lookup` for points stored as (..., 3, M) -> (..., M) int8."""
        index, inside = _flat_index(points_t, self.origin, self.voxel_m, self.labels.shape)
        out = np.where(inside, np.take(self.labels.reshape(-1), index, mode="clip"), np.int8(FREE))
        return np.where(points_t[..., 2, :] < self.table_z, np.int8(BIN_VOXEL), out)


def _cell_owners(flat: np.ndarray, owner: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The voxels instances fill and who fills them: flat voxel indices (P,) and their owners (P,)
    (0..count-1)  ->  (cells (C,) sorted, distinct; values (C,) int8: the one owner, or
    :data:`SHARED_VOXEL` where several instances fill the cell).

    One sort of the 1-D keys ``cell * count + owner`` (the lexicographic order of the pairs)."""
    keys = np.unique(flat.astype(np.int64) * max(count, 1) + owner)
    cell, who = np.divmod(keys, max(count, 1))
    starts = np.flatnonzero(np.concatenate([[True], cell[1:] != cell[:-1]])) if len(cell) else np.zeros(0, np.int64)
    counts = np.diff(np.append(starts, len(cell)))
    values = np.where(counts > 1, SHARED_VOXEL, who[starts]).astype(np.int8)
    return cell[starts], values


def _fill_bin(labels: np.ndarray, lo: np.ndarray, voxel_m: float, bin_config: BinConfig) -> None:
    """Mark the bin: below the floor surface inside it, below the wall top over the walls, and
    below the table top elsewhere."""
    shape = labels.shape
    table_z = -bin_config.floor_thickness_m
    axes = [lo[k] + np.arange(shape[k]) * voxel_m for k in range(3)]
    X, Y = np.meshgrid(axes[0], axes[1], indexing="ij")
    inner = (np.abs(X) <= bin_config.inner_length_m / 2) & (np.abs(Y) <= bin_config.inner_width_m / 2)
    wall = (np.abs(X) <= bin_config.inner_length_m / 2 + bin_config.wall_thickness_m) & (
        np.abs(Y) <= bin_config.inner_width_m / 2 + bin_config.wall_thickness_m
    )
    surface = np.where(
        inner, bin_config.floor_height(np.stack([X, Y], -1)), np.where(wall, bin_config.wall_height_m, table_z)
    )
    labels[axes[2][None, None, :] <= surface[..., None]] = BIN_VOXEL


def _dilate_labels(labels: np.ndarray) -> np.ndarray:
    """Grow every solid by one voxel (3x3x3); where two different solids grow into one voxel it
    becomes :data:`SHARED_VOXEL`.

    A voxel's result depends only on the set of labels in its 3x3x3 neighbourhood: free where all
    are free, the one solid's label where one solid is there, shared where two or more are. That is
    a separable maximum (int8: free = -1 is the least) and minimum (as uint8: free = 255 is the
    greatest) of the neighbourhood: the two agree exactly when a single solid is there."""
    high = labels.copy()
    low = labels.view(np.uint8).copy()
    for axis in range(3):
        for grid, grow in ((high, np.maximum), (low, np.minimum)):
            _grow_along(grid, axis, grow)
    single = low == high.view(np.uint8)
    return np.where(high == FREE, np.int8(FREE), np.where(single, high, np.int8(SHARED_VOXEL)))


def _grow_along(grid: np.ndarray, axis: int, grow: np.ufunc) -> None:
    """In place: each voxel of ``grid`` becomes ``grow`` (np.maximum / np.minimum) of itself and its two
    neighbours along ``axis`` (the neighbours as they were before)."""
    before = grid.copy()
    s_lo = [slice(None)] * 3
    s_hi = [slice(None)] * 3
    s_lo[axis], s_hi[axis] = slice(0, -1), slice(1, None)
    lo, hi = tuple(s_lo), tuple(s_hi)
    grow(grid[lo], before[hi], out=grid[lo])
    grow(grid[hi], before[lo], out=grid[hi])
