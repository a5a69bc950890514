"""The parallel-jaw gripper: a typed description, loaded from a TOML or JSON file.

Every command takes ``--gripper FILE`` and may override single fields; the default is the package's
``model/grippers/default.toml`` (:func:`model.grippers.default_gripper_file`), the gripper the sample
scenes were made for.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from store.errors import ConfigError, NotFoundError, check_fields


@dataclass(frozen=True)
class Gripper:
    """Parallel-jaw gripper geometry, metres.

    opening_min_m / opening_max_m: the range of distances between the contacts it can grasp.
    finger_width_m: finger extent along the jaw (perpendicular to the closing direction, in the
        plane of the fingers): the grasp rectangle's d.
    finger_depth_m: how far the fingertips reach past the grasp centre along the approach.
    finger_thickness_m: finger extent along the closing direction.
    palm_width_m: the palm's extent along the closing direction (behind the fingers).
    mu: Coulomb friction coefficient at the contacts; the friction-cone half-angle is atan(mu).
    approach_length_m: L, the length of the approach pose vector v (grasp centre -> its tip).
    """

    name: str
    opening_min_m: float
    opening_max_m: float
    finger_width_m: float
    finger_depth_m: float
    finger_thickness_m: float
    palm_width_m: float
    mu: float
    approach_length_m: float

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"gripper {self.name!r}: {f.name} must be a positive number, got {value!r}")
        if self.opening_min_m >= self.opening_max_m:
            raise ConfigError(
                f"gripper {self.name!r}: opening_min_m ({self.opening_min_m}) must be below opening_max_m ({self.opening_max_m})"
            )

    @property
    def friction_half_angle_rad(self) -> float:
        """Half-angle of the friction cone, atan(mu)."""
        return math.atan(self.mu)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], origin: str = "gripper") -> Gripper:
        names = check_fields(data, cls, origin, "gripper field")
        missing = sorted(names - set(data))
        if missing:
            raise ConfigError(f"{origin}: missing gripper field(s) {', '.join(missing)}")
        values: dict[str, Any] = {k: (str(v) if k == "name" else _number(origin, k, v)) for k, v in data.items()}
        try:
            return cls(**values)
        except ConfigError as error:
            raise ConfigError(f"{origin}: {error}") from None

    @classmethod
    def load(cls, path: Path | str) -> Gripper:
        """Read a gripper from a ``.toml`` (optionally under a ``[gripper]`` table) or ``.json`` file."""
        path = Path(path)
        try:
            text = path.read_text()
        except FileNotFoundError as error:
            raise NotFoundError(f"{path}: cannot read gripper file ({error.strerror})") from None
        except OSError as error:
            raise ConfigError(f"{path}: cannot read gripper file ({error.strerror})") from None
        try:
            data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as error:
            raise ConfigError(f"{path}: not a valid gripper file ({error})") from None
        if isinstance(data, dict) and isinstance(data.get("gripper"), dict):
            data = data["gripper"]
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a table of gripper fields")
        return cls.from_dict(data, origin=str(path))

    def with_overrides(self, **overrides: float | None) -> Gripper:
        """A copy with the non-None fields replaced (command-line overrides); validated again."""
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})


def _number(origin: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{origin}: gripper field {key} must be a number, got {value!r}")
    return float(value)
