"""Labelling hotkeys: the defaults and a remappable TOML file.

File format (every key optional; the value is one letter, one digit or one of the special keys
``space enter escape tab backspace delete insert home end pageup pagedown arrowup arrowdown
arrowleft arrowright``)::

    [hotkeys]
    feasible = "F"
    infeasible = "X"
    skip = "S"
    undo = "Z"
    next = "N"
    previous = "P"
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

from store.errors import ConfigError, NotFoundError, check_fields

SPECIAL_KEYS = frozenset(
    "space enter escape tab backspace delete insert home end pageup pagedown "
    "arrowup arrowdown arrowleft arrowright".split()
)


@dataclass(frozen=True)
class Hotkeys:
    """One key per labelling action (viser hotkey names: ``"F"``, ``"7"``, ``"arrowright"`` ...)."""

    feasible: str = "F"
    infeasible: str = "X"
    skip: str = "S"
    undo: str = "Z"
    next: str = "N"
    previous: str = "P"
    help: str = "H"
    centre: str = "C"

    def __post_init__(self) -> None:
        seen: dict[str, str] = {}
        for f in fields(self):
            key = getattr(self, f.name)
            if not is_valid_key(key):
                raise ConfigError(
                    f"hotkeys: {f.name} = {key!r} is not a key (one letter A-Z, one digit, or one of "
                    f"{', '.join(sorted(SPECIAL_KEYS))})"
                )
            if key in seen:
                raise ConfigError(f"hotkeys: {f.name} and {seen[key]} are both bound to {key!r}")
            seen[key] = f.name

    def actions(self) -> dict[str, str]:
        """action name -> key, in the order of the fields."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def load(cls, path: Path | str) -> Hotkeys:
        """Read ``[hotkeys]`` from a TOML file; keys not given keep their defaults."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError as error:
            raise NotFoundError(f"{path}: cannot read hotkey file ({error.strerror})") from None
        except OSError as error:
            raise ConfigError(f"{path}: cannot read hotkey file ({error.strerror})") from None
        except tomllib.TOMLDecodeError as error:
            raise ConfigError(f"{path}: not valid TOML ({error})") from None
        table = data.get("hotkeys", data)
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [hotkeys] must be a table")
        check_fields(table, cls, str(path), "hotkey action", list_known=True)
        values = {}
        for name, key in table.items():
            if not isinstance(key, str):
                raise ConfigError(f"{path}: hotkey {name} must be a string, got {key!r}")
            values[name] = normalise_key(key)
        try:
            return cls(**values)
        except ConfigError as error:
            raise ConfigError(f"{path}: {error}") from None


def normalise_key(key: str) -> str:
    """``"f"`` -> ``"F"``, ``"ArrowRight"`` -> ``"arrowright"``."""
    key = key.strip()
    return key.upper() if len(key) == 1 else key.lower()


def is_valid_key(key: str) -> bool:
    return (len(key) == 1 and (key.isdigit() or ("A" <= key <= "Z"))) or key in SPECIAL_KEYS
