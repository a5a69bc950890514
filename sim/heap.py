"""Heaps: copies of one part dropped into the bin with MuJoCo, seeded, until at rest.

Parts fall in waves of a few at a time from just above the current heap (so that no two start
overlapping and none falls far); parts waiting for their wave are parked far outside the bin. After
the last wave the simulation runs until every part is at rest (or a time limit). Same seed, same
heap: MuJoCo is deterministic on one thread.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Annotated, Any

import numpy as np
import tyro
from scipy.spatial.transform import Rotation

from sim.bin import BinConfig
from sim.parts import CollisionShape, Part
from store.errors import ConfigError


@dataclass(frozen=True)
class HeapConfig:
    """How a heap is made.

    count_min / count_max: number of parts dropped, drawn uniformly in this range per heap.
    per_wave: parts released together; wave_interval_s: simulated time between waves.
    settle_time_s: the longest simulated time after the last wave; rest_speed_m_s /
        rest_spin_rad_s: every part slower than this counts as at rest.
    timestep_s: physics step; friction: sliding friction coefficient between parts and bin.
    """

    count_min: int = 20
    """Fewest parts dropped per heap."""
    count_max: int = 25
    """Most parts dropped per heap."""
    # the physics' settings have no flag (``binpick synth`` parses this class)
    per_wave: Annotated[int, tyro.conf.Suppress] = 3
    wave_interval_s: Annotated[float, tyro.conf.Suppress] = 0.35
    settle_time_s: Annotated[float, tyro.conf.Suppress] = 4.0
    rest_speed_m_s: Annotated[float, tyro.conf.Suppress] = 0.005
    rest_spin_rad_s: Annotated[float, tyro.conf.Suppress] = 0.05
    timestep_s: Annotated[float, tyro.conf.Suppress] = 0.002
    friction: Annotated[float, tyro.conf.Suppress] = 0.6

    def __post_init__(self) -> None:
        if not 1 <= self.count_min <= self.count_max:
            raise ConfigError(f"heap: need 1 <= count_min <= count_max, got {self.count_min}, {self.count_max}")
        if self.per_wave < 1:
            raise ConfigError(f"heap: per_wave must be >= 1, got {self.per_wave}")
        for key in ("wave_interval_s", "settle_time_s", "rest_speed_m_s", "rest_spin_rad_s", "timestep_s", "friction"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"heap: {key} must be positive, got {getattr(self, key)!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class Heap:
    """A settled heap. T_world_object: (N, 4, 4) float64 poses of the parts inside the bin (world =
    bin frame, metres); dropped: how many were dropped (some may have left the bin); sim_time_s:
    simulated seconds; at_rest: whether every part came to rest before the time limit."""

    T_world_object: np.ndarray
    dropped: int
    sim_time_s: float
    at_rest: bool


def _mujoco() -> Any:
    """The ``mujoco`` module (an optional dependency: the ``sim`` extra)."""
    try:
        import mujoco
    except ImportError:  # pragma: no cover - only without the extra
        raise ConfigError("binpick synth needs MuJoCo: pip install 'binpick[sim]'") from None
    return mujoco


def _fmt(values: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(values))


def _geom_xml(shape: CollisionShape, mesh_name: str | None, extra: str) -> str:
    pose = f'pos="{_fmt(shape.pos)}" quat="{_fmt(shape.quat_wxyz)}"'
    if shape.kind == "box":
        return f'<geom type="box" size="{_fmt(shape.size)}" {pose} {extra}/>'
    if shape.kind == "cylinder":
        return f'<geom type="cylinder" size="{_fmt(shape.size)}" {pose} {extra}/>'
    return f'<geom type="mesh" mesh="{mesh_name}" {extra}/>'


def heap_mjcf(part: Part, bin_config: BinConfig, count: int, config: HeapConfig) -> str:
    """The MuJoCo model (MJCF text) of the bin and ``count`` free copies of ``part``."""
    assets, bin_geoms, part_geoms = [], [], []
    for k, shape in enumerate(bin_config.collision_shapes()):
        name = f"bin{k}"
        if shape.kind == "mesh":
            assets.append(f'<mesh name="{name}" vertex="{_fmt(shape.vertices)}"/>')  # type: ignore[arg-type]
        bin_geoms.append(_geom_xml(shape, name, 'rgba="0.2 0.2 0.2 1"'))
    density = f'density="{part.density_kg_m3:.6g}"'
    for k, shape in enumerate(part.collision):
        name = f"part{k}"
        if shape.kind == "mesh":
            assets.append(f'<mesh name="{name}" vertex="{_fmt(shape.vertices)}"/>')  # type: ignore[arg-type]
        part_geoms.append(_geom_xml(shape, name, density))
    bodies = [
        f'<body name="p{i}" pos="{100 + 2 * i} 0 0"><freejoint/>{"".join(part_geoms)}</body>' for i in range(count)
    ]
    return f"""<mujoco model="heap">
  <compiler angle="radian"/>
  <option timestep="{config.timestep_s}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default><geom friction="{config.friction} 0.005 0.0001" condim="3" solref="0.004 1"/></default>
  <asset>{"".join(assets)}</asset>
  <worldbody>{"".join(bin_geoms)}{"".join(bodies)}</worldbody>
</mujoco>"""


def simulate_heap(part: Part, bin_config: BinConfig, config: HeapConfig, rng: np.random.Generator) -> Heap:
    """Drop ``count`` copies of ``part`` (count drawn from the config's range) into the bin."""
    mujoco = _mujoco()

    count = int(rng.integers(config.count_min, config.count_max + 1))
    model = mujoco.MjModel.from_xml_string(heap_mjcf(part, bin_config, count, config))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    radius = part.bounding_radius_m
    a = max(bin_config.inner_length_m / 2 - radius, 0.0)
    b = max(bin_config.inner_width_m / 2 - radius, 0.0)
    quats = Rotation.random(count, rng=rng).as_quat(scalar_first=True)
    steps_per_wave = max(1, round(config.wave_interval_s / config.timestep_s))
    for start in range(0, count, config.per_wave):  # one iteration per wave, a handful in all
        wave = range(start, min(start + config.per_wave, count))
        top = _heap_top(data, start, bin_config)
        for j, i in enumerate(wave):  # the few parts of this wave
            x, y = rng.uniform(-a, a), rng.uniform(-b, b)
            z = top + radius * (2 * j + 1.2)
            adr = 7 * i
            data.qpos[adr : adr + 7] = [x, y, z, *quats[i]]
            data.qvel[6 * i : 6 * i + 6] = 0.0
        mujoco.mj_step(model, data, nstep=steps_per_wave)
    at_rest = _run_until_rest(model, data, count, config)
    poses = _poses(data, count)
    inside = _inside_bin(poses[:, :3, 3], bin_config)
    return Heap(T_world_object=poses[inside], dropped=count, sim_time_s=float(data.time), at_rest=at_rest)


def _heap_top(data: Any, placed: int, bin_config: BinConfig) -> float:
    """Height to release the next wave from: above the highest part placed so far (or the rim)."""
    if placed == 0:
        return bin_config.base_rise_m
    z = data.qpos.reshape(-1, 7)[:placed, 2]
    return float(max(z.max(), bin_config.base_rise_m))


def _poses(data: Any, count: int) -> np.ndarray:
    q = np.asarray(data.qpos, dtype=np.float64).reshape(count, 7)
    T = np.tile(np.eye(4), (count, 1, 1))
    T[:, :3, :3] = Rotation.from_quat(q[:, 3:], scalar_first=True).as_matrix()
    T[:, :3, 3] = q[:, :3]
    return T


def _inside_bin(positions: np.ndarray, bin_config: BinConfig) -> np.ndarray:
    """(N, 3) world positions -> (N,) bool, inside the bin's walls and above its floor."""
    x, y, z = positions.T
    return (
        (np.abs(x) < bin_config.inner_length_m / 2)
        & (np.abs(y) < bin_config.inner_width_m / 2)
        & (z > -bin_config.floor_thickness_m)
        & (z < bin_config.wall_height_m + 0.5)
        & np.isfinite(positions).all(axis=1)
    )


def settle_from(
    part: Part, bin_config: BinConfig, T_world_object: np.ndarray, config: HeapConfig,
    velocity: np.ndarray | None = None,
) -> Heap:  # fmt: skip
    """Let parts at given poses (N, 4, 4) settle again (e.g. after one was picked out of the heap).

    Starts from the given poses, at rest or with ``velocity`` (N, 6): each part's linear (world
    frame, m/s) and angular (its own frame, rad/s) velocity, e.g. :func:`shake_velocities`; then
    simulates until every part is at rest again or ``config.settle_time_s`` has passed; parts that
    leave the bin are dropped from the result.
    """
    mujoco = _mujoco()

    poses = np.asarray(T_world_object, dtype=np.float64).reshape(-1, 4, 4)
    count = len(poses)
    if count == 0:
        return Heap(T_world_object=poses, dropped=0, sim_time_s=0.0, at_rest=True)
    model = mujoco.MjModel.from_xml_string(heap_mjcf(part, bin_config, count, config))
    data = mujoco.MjData(model)
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat(scalar_first=True)
    data.qpos[:] = np.concatenate([poses[:, :3, 3], quats], axis=1).reshape(-1)
    data.qvel[:] = 0.0 if velocity is None else np.asarray(velocity, dtype=np.float64).reshape(count * 6)
    mujoco.mj_forward(model, data)
    at_rest = _run_until_rest(model, data, count, config)
    result = _poses(data, count)
    inside = _inside_bin(result[:, :3, 3], bin_config)
    return Heap(T_world_object=result[inside], dropped=count, sim_time_s=float(data.time), at_rest=at_rest)


def shake_velocities(count: int, rng: np.random.Generator, speed_m_s: float, spin_rad_s: float) -> np.ndarray:
    """(count, 6) a bin shake's kick for :func:`settle_from`: each part thrown at ``speed_m_s`` (m/s) in
    a random direction that always points up (a normal draw with its vertical part made positive and
    raised by 0.5 before normalising), and spun with each angular component uniform in
    +-``spin_rad_s`` (rad/s)."""
    direction = rng.normal(size=(count, 3))
    direction[:, 2] = np.abs(direction[:, 2]) + 0.5
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    spin = rng.uniform(-spin_rad_s, spin_rad_s, size=(count, 3))
    return np.concatenate([speed_m_s * direction, spin], axis=1)


def _run_until_rest(model: Any, data: Any, count: int, config: HeapConfig) -> bool:
    """Step until every part is slower than the rest thresholds (checked every 0.1 s) or the settle time is up."""
    mujoco = _mujoco()

    check_every = max(1, round(0.1 / config.timestep_s))
    settle_steps = round(config.settle_time_s / config.timestep_s)
    done = 0
    while done < settle_steps:
        mujoco.mj_step(model, data, nstep=check_every)
        done += check_every
        v = data.qvel.reshape(count, 6)
        if np.abs(v[:, :3]).max() < config.rest_speed_m_s and np.abs(v[:, 3:]).max() < config.rest_spin_rad_s:
            return True
    return False
