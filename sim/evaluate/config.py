"""The settings of an evaluate-sim run (:class:`EvaluateConfig`) and their validation.

The fields' docstrings are the ``binpick evaluate-sim`` flags' help (the CLI parses this class
directly); fields marked ``tyro.conf.Suppress`` have no flag.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Annotated, Any

import tyro

from model.collision import CollisionCheckConfig
from store.errors import ConfigError

#: the four procedural parts of sim.parts (two small, two wide)
PARTS = ("tee", "bracket", "flange", "channel")
#: the seed step between the held-out heaps of consecutive parts (a part's heaps depend on its place in ``parts``)
PART_SEED_STEP = 7919


@dataclass(frozen=True)
class EvaluateConfig:
    """How the held-out heaps are made and emptied (:mod:`sim.evaluate`).

    ceilings: label every candidate of every state (the ceilings and ``vertical_fails_share``;
    about a second per state). collision_check: both arms of the model try first the candidates
    whose gripper, on the arm's approach, hits nothing seen in the depth (:mod:`model.collision`,
    with ``check``'s settings). vertical_fallback (with the check): where the predicted approach
    hits something seen and the approach straight down does not, the 6-DoF arm comes straight
    down. shake_when_blocked (with the check): when the 6-DoF arm has no candidate left on a state
    that the check finds free, the bin is shaken (every part kicked at ``shake_speed_m_s`` and spun
    at up to ``shake_spin_rad_s``, :func:`sim.heap.shake_velocities`, then settled in MuJoCo) and
    captured again instead of trying a candidate it sees collide; after ``max_shakes`` shakes in a
    row without a pick the heap ends (``blocked``). min_score (with shaking): a candidate scored
    below it counts as not free for both arms (the bin is shaken rather than trying a grasp the
    model itself doubts; None: every score is tried).
    """

    parts: tuple[str, ...] = PARTS
    """Parts (sim.parts names or mesh files in metres). A part's held-out heaps depend on its place in this list (seed + 7919 x place): compare runs made with the same list."""
    heaps: int = 12
    """Held-out heaps per part (each emptied; the default run takes about 25 minutes on the 2-core machine)."""
    max_failures: int = 3
    """Consecutive failed picks that end a heap."""
    max_attempts: int = 0
    """Attempts per heap at most (0: until the bin is empty or --max-failures)."""
    seed: int = 900_001
    """Base seed of the held-out heaps (datasets are made with other seeds)."""
    count_min: Annotated[int, tyro.conf.Suppress] = 20
    """Parts per heap, at least."""
    count_max: Annotated[int, tyro.conf.Suppress] = 25
    """Parts per heap, at most."""
    workers: int = 1
    """Worker processes."""
    max_candidates: Annotated[int, tyro.conf.Suppress] = 1000
    """The candidate sampler's cap per state."""
    ceilings: Annotated[bool, tyro.conf.Suppress] = True
    """Label every candidate of every state (the ceilings, ``vertical_fails_share``; the CLI's --no-ceilings)."""
    bootstrap: Annotated[int, tyro.conf.Suppress] = 2000
    """Resamples of the heap-bootstrap intervals."""
    collision_check: bool = False
    """Both arms of the model try first the candidates whose gripper, on that arm's approach, hits nothing seen in the depth (model.collision)."""
    turn_approach: bool = False
    """With --collision-check: a predicted approach that hits something is turned about the stroke until it is free (6-DoF arm)."""
    vertical_fallback: bool = False
    """With --collision-check: where the predicted approach hits something seen in the depth and straight down does not, the 6-DoF arm comes straight down."""
    shake_when_blocked: bool = False
    """With --collision-check: when the 6-DoF arm has no candidate left that the check finds free, shake the bin (MuJoCo) and capture again instead of trying one it sees collide."""
    max_shakes: int = 2
    """With --shake-when-blocked: shakes in a row without a pick before the heap ends (stop "blocked")."""
    shake_speed_m_s: Annotated[float, tyro.conf.Suppress] = 0.6
    """A shake's kick speed of every part (m/s)."""
    shake_spin_rad_s: Annotated[float, tyro.conf.Suppress] = 6.0
    """A shake's spin of every part, at most (rad/s)."""
    min_score: float | None = None
    """With --shake-when-blocked: both arms count a candidate scored below this (0-1) as not free, so the bin is shaken rather than trying it."""
    check: CollisionCheckConfig = field(default_factory=CollisionCheckConfig)
    """With --collision-check: its volume and tolerance (--check.tip-clearance-m, --check.max-hits, ...)."""

    def __post_init__(self) -> None:
        if not self.parts:
            raise ConfigError("evaluate: need at least one part")
        for key in ("heaps", "max_failures", "workers", "max_candidates", "bootstrap"):
            if getattr(self, key) < 1:
                raise ConfigError(f"evaluate: {key} must be >= 1, got {getattr(self, key)}")
        for name in ("turn_approach", "vertical_fallback", "shake_when_blocked"):
            if getattr(self, name) and not self.collision_check:
                raise ConfigError(f"evaluate: {name} needs collision_check (it looks for a free approach)")
        if self.max_shakes < 1 or not (self.shake_speed_m_s > 0 and self.shake_spin_rad_s >= 0):
            raise ConfigError(
                "evaluate: need max_shakes >= 1, shake_speed_m_s > 0 and shake_spin_rad_s >= 0, got "
                f"{self.max_shakes}, {self.shake_speed_m_s}, {self.shake_spin_rad_s}"
            )
        if self.max_attempts < 0:
            raise ConfigError(f"evaluate: max_attempts must be >= 0, got {self.max_attempts}")
        if self.min_score is not None:
            if not self.shake_when_blocked:
                raise ConfigError("evaluate: min_score needs shake_when_blocked (below it the bin is shaken)")
            if not 0.0 < self.min_score < 1.0:
                raise ConfigError(f"evaluate: min_score must be in (0, 1), got {self.min_score}")
        if not 1 <= self.count_min <= self.count_max:
            raise ConfigError(f"evaluate: need 1 <= count_min <= count_max, got {self.count_min}, {self.count_max}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["parts"] = list(self.parts)
        return d

    def run_key(self) -> dict[str, Any]:
        """What a resumed run must share with the rows file (heaps and workers may differ; the
        check's settings only where the check is on)."""
        key = {k: v for k, v in self.to_dict().items() if k not in ("heaps", "workers", "bootstrap")}
        for name in ("collision_check", "turn_approach", "vertical_fallback", "shake_when_blocked"):
            if not getattr(self, name):  # older rows files resume
                del key[name]
        if not self.shake_when_blocked:
            for name in ("max_shakes", "shake_speed_m_s", "shake_spin_rad_s"):
                del key[name]
        if self.min_score is None:
            del key["min_score"]
        if not self.collision_check:
            del key["check"]
        return key


def part_seed(config: EvaluateConfig, part_index: int) -> int:
    """The seed of the held-out heaps of the part at ``part_index`` in ``config.parts``."""
    return config.seed + PART_SEED_STEP * part_index
