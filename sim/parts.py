"""Parts for synthetic heaps: four procedural industrial parts and user CAD meshes.

Every part is a watertight ``trimesh.Trimesh`` in its object frame (metres, origin at the centre of
mass) for rendering and ground truth, plus a composition of convex collision shapes for physics
(MuJoCo primitives for the procedural parts; convex hulls of mesh pieces for a user mesh).

The procedural parts are in the spirit of the paper's objects A-D, sized for a parallel-jaw gripper
of about 60 mm stroke: two small parts (``tee``: a T-pipe fitting, ``bracket``: an L-bracket) and two
wide ones (``flange``: a blind flange, ``channel``: a U-channel).

**What makes a part wide** is the width the gripper closes across: 50-52 mm (the flange's
diameter, the channel's width), close to the 60 mm stroke, on contact faces only 12-16 mm high
(the channel's walls, the flange's rim). A part lying tilted by ``theta`` puts its two contacts
``w sin(theta)`` apart in height (22 mm at 25 degrees for w = 50 mm): a 4-DoF gripper coming
straight down closes on a horizontal line that misses the lower contact face or meets the faces
outside the friction cone, while a 6-DoF approach perpendicular to the stroke closes along it
(the paper's mechanism). The small parts are grasped across 20-30 mm, where the same tilt opens
a gap of a few millimetres.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from store.errors import ConfigError, NotFoundError

ShapeKind = Literal["box", "cylinder", "mesh"]

#: File units a user mesh may be given in, as metres per unit.
MESH_UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


@dataclass(frozen=True, eq=False)
class CollisionShape:
    """One convex collision shape in the object frame.

    kind: ``box`` (size = half extents, 3), ``cylinder`` (size = (radius, half length) along its z),
        or ``mesh`` (``vertices`` (K, 3) whose convex hull is the shape; size unused).
    pos: (3,) metres; quat_wxyz: (4,) orientation of the shape's own frame in the object frame.
    """

    kind: ShapeKind
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    vertices: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Part:
    """A rigid part: render/ground-truth mesh and physics shapes, both in the object frame.

    name: short identifier (``tee``, ``bracket``, ``flange``, ``channel`` or a mesh file's stem).
    mesh: watertight triangle mesh, metres, origin at the centre of mass.
    collision: convex shapes approximating ``mesh`` for the physics engine.
    wide: True for the paper's "wide" kind of object (where 4-DoF grasps suffer most).
    source: ``procedural`` or the path of the user's mesh file.
    density_kg_m3: used for the mass and inertia in the simulation.
    """

    name: str
    mesh: trimesh.Trimesh
    collision: tuple[CollisionShape, ...]
    wide: bool
    source: str = "procedural"
    density_kg_m3: float = 7800.0
    #: ``grasp_width_m``: the width the gripper closes across (what makes a part wide), and the sizes
    meta: dict[str, float] = field(default_factory=dict)

    @property
    def bounding_radius_m(self) -> float:
        """Radius of the smallest origin-centred sphere holding the mesh."""
        return float(np.linalg.norm(self.mesh.vertices, axis=1).max())

    def mesh_sha256(self) -> str:
        """Hash of the mesh geometry (vertices rounded to 0.1 um, faces)."""
        digest = hashlib.sha256()
        digest.update(np.round(np.asarray(self.mesh.vertices) * 1e7).astype(np.int64).tobytes())
        digest.update(np.asarray(self.mesh.faces, dtype=np.int64).tobytes())
        return digest.hexdigest()


def _rot_to_quat_wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    q = trimesh.transformations.quaternion_from_matrix(np.pad(R, ((0, 1), (0, 1))) + np.diag([0, 0, 0, 1.0]))
    q = q if q[0] >= 0 else -q
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


_Z_TO_X = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # maps a +z axis onto +x
_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # maps a +z axis onto +y


def _cylinder(radius: float, length: float, axis: np.ndarray, centre: tuple[float, float, float]) -> trimesh.Trimesh:
    T = np.eye(4)
    T[:3, :3] = axis
    T[:3, 3] = centre
    return trimesh.creation.cylinder(radius=radius, height=length, sections=64, transform=T)


def _box(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def _cyl_shape(radius: float, length: float, axis: np.ndarray, centre: tuple[float, float, float]) -> CollisionShape:
    return CollisionShape("cylinder", (radius, length / 2), centre, _rot_to_quat_wxyz(axis))


def _box_shape(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> CollisionShape:
    return CollisionShape("box", tuple(e / 2 for e in extents), centre)


def _finish(name: str, mesh: trimesh.Trimesh, shapes: list[CollisionShape], wide: bool, meta: dict[str, float]) -> Part:
    """Move the object frame to the mesh's centre of mass (shapes follow) and check the mesh."""
    mesh = mesh.copy()
    if not mesh.is_watertight:
        raise ConfigError(f"part {name}: procedural mesh is not watertight")
    com = np.asarray(mesh.center_mass, dtype=np.float64)
    mesh.apply_translation(-com)
    moved = [
        CollisionShape(s.kind, s.size, tuple(float(x) for x in np.asarray(s.pos) - com), s.quat_wxyz, s.vertices)  # type: ignore[arg-type]
        for s in shapes
    ]
    return Part(name=name, mesh=mesh, collision=tuple(moved), wide=wide, meta=meta)


def make_tee(
    outer_d: float = 0.028, inner_d: float = 0.020, run_length: float = 0.070, branch_length: float = 0.036,
    socket_d: float = 0.033, socket_length: float = 0.012,
) -> Part:  # fmt: skip
    """T-pipe fitting: a hollow run along x, a hollow branch along +y from the run's axis, and a
    wider socket ring at each of the three ends. Small part."""
    ro, ri, rs = outer_d / 2, inner_d / 2, socket_d / 2
    half = run_length / 2
    outer = [
        _cylinder(ro, run_length, _Z_TO_X, (0, 0, 0)),
        _cylinder(ro, branch_length, _Z_TO_Y, (0, branch_length / 2, 0)),
        _cylinder(rs, socket_length, _Z_TO_X, (half - socket_length / 2, 0, 0)),
        _cylinder(rs, socket_length, _Z_TO_X, (-half + socket_length / 2, 0, 0)),
        _cylinder(rs, socket_length, _Z_TO_Y, (0, branch_length - socket_length / 2, 0)),
    ]
    inner = [
        _cylinder(ri, run_length + 0.004, _Z_TO_X, (0, 0, 0)),
        _cylinder(ri, branch_length + 0.002, _Z_TO_Y, (0, branch_length / 2 + 0.001, 0)),
    ]
    mesh = trimesh.boolean.difference([trimesh.boolean.union(outer), trimesh.boolean.union(inner)])
    shapes = [
        _cyl_shape(ro, run_length - 2 * socket_length, _Z_TO_X, (0, 0, 0)),
        _cyl_shape(ro, branch_length - socket_length, _Z_TO_Y, (0, (branch_length - socket_length) / 2, 0)),
        _cyl_shape(rs, socket_length, _Z_TO_X, (half - socket_length / 2, 0, 0)),
        _cyl_shape(rs, socket_length, _Z_TO_X, (-half + socket_length / 2, 0, 0)),
        _cyl_shape(rs, socket_length, _Z_TO_Y, (0, branch_length - socket_length / 2, 0)),
    ]
    return _finish(
        "tee", mesh, shapes, wide=False, meta={"outer_d": outer_d, "run_length": run_length, "grasp_width_m": outer_d}
    )


def make_bracket(
    base_length: float = 0.050, leg_height: float = 0.040, width: float = 0.030, thickness: float = 0.005,
    hole_d: float = 0.007,
) -> Part:  # fmt: skip
    """L-bracket: a base plate along x and an upright leg along z at one end, each with a hole, and
    a triangular gusset in the middle of the inside corner. Small part."""
    t = thickness
    base = _box((base_length, width, t), (base_length / 2, 0, t / 2))
    leg = _box((t, width, leg_height), (t / 2, 0, leg_height / 2))
    gusset_pts = np.array([[t, -0.002, t], [t + 0.016, -0.002, t], [t, -0.002, t + 0.016]])
    gusset = trimesh.convex.convex_hull(np.vstack([gusset_pts, gusset_pts + np.array([0.0, 0.004, 0.0])]))
    holes = [
        _cylinder(hole_d / 2, 3 * t, np.eye(3), (base_length * 0.65, 0, t / 2)),
        _cylinder(hole_d / 2, 3 * t, _Z_TO_X, (t / 2, 0, leg_height * 0.65)),
    ]
    mesh = trimesh.boolean.difference([trimesh.boolean.union([base, leg, gusset]), *holes])
    shapes = [
        _box_shape((base_length, width, t), (base_length / 2, 0, t / 2)),
        _box_shape((t, width, leg_height - t), (t / 2, 0, t + (leg_height - t) / 2)),
    ]
    return _finish("bracket", mesh, shapes, wide=False, meta={"width": width, "thickness": t, "grasp_width_m": width})


def make_flange(
    plate_d: float = 0.052, plate_thickness: float = 0.016, bolt_d: float = 0.006, bolt_circle_d: float = 0.040
) -> Part:
    """Blind flange: a round plate with four bolt holes (no hub, no bore: nothing between the rims
    for the depth edges to stop at). Wide part: the gripper closes across its 52 mm diameter
    (``plate_d``) on a rim only ``plate_thickness`` high (thick enough for the fingers to reach
    past the contacts when it lies flat)."""
    plate = _cylinder(plate_d / 2, plate_thickness, np.eye(3), (0, 0, plate_thickness / 2))
    cut = []
    for k in range(4):
        a = np.pi / 4 + k * np.pi / 2
        centre = (bolt_circle_d / 2 * np.cos(a), bolt_circle_d / 2 * np.sin(a), plate_thickness / 2)
        cut.append(_cylinder(bolt_d / 2, plate_thickness + 0.01, np.eye(3), centre))
    mesh = trimesh.boolean.difference([plate, *cut])
    shapes = [_cyl_shape(plate_d / 2, plate_thickness, np.eye(3), (0, 0, plate_thickness / 2))]
    return _finish(
        "flange",
        mesh,
        shapes,
        wide=True,
        meta={"plate_d": plate_d, "thickness": plate_thickness, "grasp_width_m": plate_d},
    )


def make_channel(length: float = 0.120, width: float = 0.050, height: float = 0.012, wall: float = 0.004) -> Part:
    """U-channel: a web along x (``length`` x ``width``) with two low side walls along +z. Wide
    part: the gripper closes across its 50 mm ``width``, on walls (or web edges) only 12 mm high."""
    web = (length, width, wall), (0, 0, wall / 2)
    left = (length, wall, height), (0, -(width - wall) / 2, height / 2)
    right = (length, wall, height), (0, (width - wall) / 2, height / 2)
    boxes = [web, left, right]
    mesh = trimesh.boolean.union([_box(e, c) for e, c in boxes])
    shapes = [_box_shape(e, c) for e, c in boxes]
    return _finish("channel", mesh, shapes, wide=True, meta={"length": length, "width": width, "grasp_width_m": width})


PROCEDURAL: dict[str, Callable[[], Part]] = {
    "tee": make_tee,
    "bracket": make_bracket,
    "flange": make_flange,
    "channel": make_channel,
}


def load_mesh_part(path: Path | str, units: str, *, wide: bool | None = None, pieces: int = 8, seed: int = 0) -> Part:
    """A user's CAD mesh (STL, OBJ or PLY) as a part.

    units: the file's length unit, one of :data:`MESH_UNITS` (CAD files carry none).
    wide: whether it counts as a wide part; by default, when its largest extent exceeds 80 mm.
    pieces: the number of convex pieces of its collision shape: the surface is split by k-means of
        surface samples and each piece's convex hull is one shape (an approximate convex decomposition).
    """
    path = Path(path)
    if units not in MESH_UNITS:
        raise ConfigError(f"--units: expected one of {', '.join(MESH_UNITS)}, got {units!r}")
    if path.suffix.lower() not in (".stl", ".obj", ".ply"):
        raise ConfigError(f"{path}: part mesh must be .stl, .obj or .ply")
    if not path.is_file():
        raise NotFoundError(f"{path}: no such mesh file")
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as error:  # trimesh raises many kinds for corrupt files
        raise ConfigError(f"{path}: cannot read mesh ({error})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ConfigError(f"{path}: no triangles in the mesh")
    mesh = loaded.copy()
    mesh.apply_scale(MESH_UNITS[units])
    mesh.merge_vertices()
    extent = float(mesh.extents.max())
    if not 0.002 <= extent <= 1.0:
        raise ConfigError(
            f"{path}: largest extent {extent:.4g} m with --units {units}; expected 2 mm to 1 m (wrong units?)"
        )
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        raise ConfigError(f"{path}: mesh is not watertight (closed); ground truth needs a closed surface")
    if mesh.volume < 0:
        mesh.invert()
    mesh.apply_translation(-mesh.center_mass)
    shapes = convex_pieces(mesh, pieces, seed)
    is_wide = extent > 0.08 if wide is None else wide
    return Part(name=path.stem, mesh=mesh, collision=shapes, wide=is_wide, source=str(path))


def convex_pieces(mesh: trimesh.Trimesh, pieces: int, seed: int) -> tuple[CollisionShape, ...]:
    """Approximate convex decomposition: k-means clusters of surface samples, one hull per cluster."""
    from scipy.cluster.vq import kmeans2

    points = np.asarray(trimesh.sample.sample_surface(mesh, 4000, seed=seed)[0], dtype=np.float64)
    k = max(1, min(pieces, len(points) // 20))
    if k == 1:
        return (CollisionShape("mesh", vertices=np.asarray(mesh.convex_hull.vertices)),)
    _, label = kmeans2(points, k, rng=np.random.default_rng(seed), minit="++")
    shapes = []
    for cluster in range(k):  # a handful of clusters, not a loop over points
        members = points[label == cluster]
        if len(members) >= 4:
            try:
                hull = trimesh.convex.convex_hull(members)
            except Exception:  # degenerate (flat) cluster
                continue
            shapes.append(CollisionShape("mesh", vertices=np.asarray(hull.vertices)))
    return tuple(shapes)


def get_part(name_or_path: str, units: str = "m", **mesh_options: object) -> Part:
    """A procedural part by name, or a user mesh file (with its ``units``)."""
    if name_or_path in PROCEDURAL:
        return PROCEDURAL[name_or_path]()
    if Path(name_or_path).suffix.lower() in (".stl", ".obj", ".ply"):
        return load_mesh_part(name_or_path, units, **mesh_options)  # type: ignore[arg-type]
    raise ConfigError(f"--part: {name_or_path!r} is neither a part ({', '.join(PROCEDURAL)}) nor a .stl/.obj/.ply mesh")
