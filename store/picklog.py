"""Pick logs: one robot (or simulated) pick attempt per line, JSON Lines.

The format, its validator and the mapping from the simulation's rejection reasons to pick-log
failure causes live here (``binpick evaluate-sim --pick-log`` writes it; the pick import reads
it). Fields of a line:

- ``scene`` (required): the scene the camera saw for this attempt: a path relative to the log's
  folder (or absolute), or the scene's content hash as ``sha256:`` + 64 hex digits.
- the executed grasp, exactly one of:
  ``candidate_id`` (16 hex digits, :func:`store.candidates.id_to_hex`), or
  ``T_camera_gripper`` (4x4, rows, metres, the gripper frame of ``model.approach``: origin at the
  grasp centre, z the approach direction, x the closing direction) with ``width_m``, or
  ``T_world_gripper`` (4x4 in the robot's base frame, converted through the scene's
  ``T_world_camera``) with ``width_m``. ``width_m`` (the opening at the contacts, metres, in
  (0, 1]) is optional with ``candidate_id``.
- ``outcome`` (required): ``success`` or ``failure``.
- ``failure_cause``: only on a failure; one of :data:`CAUSES` or free text; or null.
- ``time``: ISO 8601 with a time zone, between 1970 and 2200 (as label files), normalised to UTC
  with milliseconds; or null.
- ``model_version``: the model that chose the grasp, or null.
- ``approach``: ``6dof`` (default) or ``4dof`` (straight down the camera axis).
- ``width_at_close_m``: the jaw opening measured after closing (metres, >= 0), or null.
- ``attempt``, ``cycle``: ids of the attempt and of the bin cycle (a non-negative integer or a
  non-empty string), or null.
- any other key is kept as it is (:attr:`PickRecord.extra`).

Every JSON number is checked wherever it sits (extra keys too): a float must be finite (``1e400``
overflows to infinity and is refused) and an integer within the 64-bit range (±(2^63 - 1)).

Bounds, checked while reading (:func:`open_pick_log`, :func:`read_lines`): a log is a regular file
(a FIFO, a device, a socket or a folder is refused before it is opened, by the scene readers' rule
:func:`store.readers.common.check_regular_file`) of at most :data:`MAX_LOG_BYTES` bytes and
:data:`MAX_LOG_LINES` lines, read in blocks, never whole; a line holds at most
:data:`MAX_LINE_BYTES` bytes (a longer one is a bad line, its bytes skipped unread into memory).

A bad line is one :class:`PickLogError` naming the file, the line number and the field. Blank
lines are skipped. :func:`read_pick_log` is all or nothing; :func:`check_lines` returns the good
records and every bad line, for an import that skips bad lines.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from store.db.connection import parse_time
from store.db.labels_io import YEARS
from store.errors import BinpickError, NotFoundError, SceneFormatError
from store.readers.common import MAX_FILE_BYTES, check_regular_file

#: the longest line of a pick log, in bytes (its line break not counted); a line is a few hundred
MAX_LINE_BYTES = 64 * 1024
#: the most lines (blank ones counted) and bytes one pick log may have; the bytes as the scene readers'
MAX_LOG_LINES = 1_000_000
MAX_LOG_BYTES = MAX_FILE_BYTES
#: the largest integer magnitude a line may hold anywhere (64-bit signed, as SQLite's integers)
MAX_INT = 2**63 - 1
#: bytes read at a time
BLOCK_BYTES = 1024 * 1024

OUTCOMES = ("success", "failure")
APPROACHES = ("6dof", "4dof")
#: failure causes with a meaning (free text is allowed too)
CAUSES = ("missed", "slipped", "collision", "double_pick", "dropped")
POSE_KEYS = ("candidate_id", "T_camera_gripper", "T_world_gripper")
KNOWN = (
    "scene", *POSE_KEYS, "width_m", "outcome", "failure_cause", "time", "model_version", "approach",
    "width_at_close_m", "attempt", "cycle",
)  # fmt: skip

#: simulation rejection reason (``sim.labels.REASONS``) -> pick-log failure cause, and why
SIM_REASON_CAUSES: dict[str, tuple[str, str]] = {
    "no_touch": ("missed", "a finger closes on nothing (or starts inside a solid): nothing is held"),
    "not_one_part": ("missed", "the jaws close on two parts or on the bin: no single part is held"),
    "contact_off_part": ("missed", "the grasp is not on the part the depth showed there"),
    "not_antipodal": ("slipped", "the contact normals lie outside the friction cone: the part slides out"),
    "width": ("missed", "the part's width at the jaws is outside the stroke: the jaws cannot hold it"),
    "occluded": ("missed", "the part is mostly under others: it cannot be pulled out"),
    "collision": ("collision", "the gripper hits another part or the bin on its way in"),
    "torque": ("slipped", "gravity's torque about the contact line exceeds the friction: the part turns out"),
    "no_candidate": ("missed", "the sampler found no grasp at all"),
}

#: failure causes that say the grasp itself was infeasible (a robot label event ``infeasible``);
#: other causes (``double_pick``, ``dropped``, free text) say nothing about the grasp: no label
INFEASIBLE_CAUSES = ("missed", "slipped", "collision")


def robot_label(success: bool, failure_cause: str | None) -> str | None:
    """The label an attempt gives its grasp: ``feasible`` on success, ``infeasible`` for a cause in
    :data:`INFEASIBLE_CAUSES`, else None (no label)."""
    if success:
        return "feasible"
    return "infeasible" if failure_cause in INFEASIBLE_CAUSES else None


_HEX16 = re.compile(r"[0-9a-fA-F]{16}")
#: the control characters (Unicode category Cc: C0, DEL and C1)
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")
_HASH = re.compile(r"sha256:[0-9a-f]{64}")


def cause_for_reason(reason: str) -> str | None:
    """The pick-log failure cause of a simulation rejection reason; None for ``feasible``.

    Raises ``KeyError`` for a reason the mapping does not know."""
    if reason == "feasible":
        return None
    return SIM_REASON_CAUSES[reason][0]


class PickLogError(BinpickError):
    """A bad pick-log line: ``str()`` is ``FILE:LINE: field: problem``."""

    def __init__(self, name: str, line: int, field_name: str | None, problem: str) -> None:
        self.name, self.line, self.field, self.problem = name, line, field_name, problem
        where = f"{field_name}: " if field_name else ""
        super().__init__(f"{name}:{line}: {where}{problem}")


class _Bad(ValueError):
    def __init__(self, field_name: str | None, problem: str) -> None:
        super().__init__(problem)
        self.field, self.problem = field_name, problem


@dataclass(frozen=True, eq=False)
class PickRecord:
    """One checked line. ``T_camera_gripper`` / ``T_world_gripper``: (4, 4) float64 or None;
    ``time``: normalised UTC text or None; ``extra``: the unknown keys, as read."""

    scene: str
    outcome: str
    candidate_id: str | None = None
    T_camera_gripper: np.ndarray | None = None
    T_world_gripper: np.ndarray | None = None
    width_m: float | None = None
    failure_cause: str | None = None
    time: str | None = None
    model_version: str | None = None
    approach: str = "6dof"
    width_at_close_m: float | None = None
    attempt: int | str | None = None
    cycle: int | str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The line as a JSON object (fields that are None left out; extra keys last)."""
        out: dict[str, Any] = {"scene": self.scene}
        for key in KNOWN[1:]:
            value = getattr(self, key)
            if value is None:
                continue
            out[key] = np.asarray(value).tolist() if isinstance(value, np.ndarray) else value
        return {**out, **self.extra}

    def line(self) -> str:
        return json.dumps(self.to_json(), ensure_ascii=False, allow_nan=False)

    def scene_path(self, log_path: Path | str) -> Path | None:
        """The scene file, resolved against the log's folder (None when ``scene`` is a hash)."""
        if self.scene_is_hash:
            return None
        path = Path(self.scene)
        return path if path.is_absolute() else Path(log_path).parent / path

    @property
    def scene_is_hash(self) -> bool:
        return bool(_HASH.fullmatch(self.scene))


def _text(value: Any, key: str, *, empty_ok: bool = False) -> str:
    if not isinstance(value, str):
        raise _Bad(key, f"expected a string, got {value!r}")
    if not empty_ok and not value.strip():
        raise _Bad(key, "must not be empty")
    if _CONTROL.search(value):  # Unicode category Cc
        raise _Bad(key, f"must not contain control characters, got {value!r}")
    return value


def _number(value: Any, key: str, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Bad(key, f"expected a number in metres, got {value!r}")
    x = float(value)
    if not np.isfinite(x) or x > hi or x < lo or (lo_open and x <= lo):
        bracket = "(" if lo_open else "["
        raise _Bad(key, f"must be in {bracket}{lo:g}, {hi:g}], got {value!r}")
    return x


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


def _pose(value: Any, key: str) -> np.ndarray:
    ok = isinstance(value, list) and len(value) == 4
    ok = ok and all(isinstance(row, list) and len(row) == 4 for row in value)
    ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for row in value for x in row)
    if not ok:
        raise _Bad(key, "expected a 4x4 matrix as 4 rows of 4 numbers")
    T = np.array(value, dtype=np.float64)
    if not np.isfinite(T).all():
        raise _Bad(key, "has a non-finite entry")
    if np.abs(T[3] - _LAST_ROW).max() > 1e-9:
        raise _Bad(key, f"last row must be 0 0 0 1, got {T[3].tolist()}")
    R = T[:3, :3]
    # orthonormal, and right-handed: the third column is the cross product of the first two (det +1)
    if np.abs(R.T @ R - _EYE3).max() > 1e-4 or float(np.linalg.det(R)) <= 0:
        raise _Bad(key, "the rotation part is not a rotation (orthonormal, determinant +1)")
    if np.abs(T[:3, 3]).max() > 100.0:
        raise _Bad(key, f"translation {T[:3, 3].tolist()} is over 100 m (millimetres instead of metres?)")
    return T


def _id(value: Any, key: str) -> int | str:
    if isinstance(value, bool):
        raise _Bad(key, f"expected a non-negative integer or a string, got {value!r}")
    if isinstance(value, int):
        if value < 0:
            raise _Bad(key, f"must not be negative, got {value}")
        return value
    return _text(value, key)


def parse_record(record: Any) -> PickRecord:
    """Check one decoded line; ``_Bad`` names the field and the problem."""
    if not isinstance(record, dict):
        raise _Bad(None, f"expected a JSON object, got {type(record).__name__}")
    for key in ("scene", "outcome"):
        if key not in record:
            raise _Bad(key, "missing (required)")
    scene = _text(record["scene"], "scene")
    outcome = record["outcome"]
    if outcome not in OUTCOMES:
        raise _Bad("outcome", f"must be one of {', '.join(OUTCOMES)}, got {outcome!r}")
    given = [k for k in POSE_KEYS if record.get(k) is not None]
    if len(given) != 1:
        detail = f"got {', '.join(given)}" if given else "got none"
        raise _Bad("candidate_id" if not given else given[1], f"give exactly one of {', '.join(POSE_KEYS)} ({detail})")
    pose_key = given[0]
    values: dict[str, Any] = {"scene": scene, "outcome": outcome}
    if pose_key == "candidate_id":
        cid = record["candidate_id"]
        if not isinstance(cid, str) or not _HEX16.fullmatch(cid):
            raise _Bad("candidate_id", f"must be 16 hex digits, got {cid!r}")
        values["candidate_id"] = cid.lower()
    else:
        values[pose_key] = _pose(record[pose_key], pose_key)
        if record.get("width_m") is None:
            raise _Bad("width_m", f"required with {pose_key}")
    if record.get("width_m") is not None:
        values["width_m"] = _number(record["width_m"], "width_m", 0.0, 1.0, lo_open=True)
    cause = record.get("failure_cause")
    if cause is not None:
        if outcome == "success":
            raise _Bad("failure_cause", f"a successful pick has no failure cause, got {cause!r}")
        values["failure_cause"] = _text(cause, "failure_cause")
    if record.get("time") is not None:
        text = _text(record["time"], "time")
        try:
            values["time"] = parse_time(text)
        except (ValueError, OverflowError) as error:
            raise _Bad("time", f"not an ISO 8601 time with a time zone ({error})") from None
        if not YEARS[0] <= int(values["time"][:4]) < YEARS[1]:
            raise _Bad("time", f"{text!r} is outside the years {YEARS[0]}-{YEARS[1] - 1}")
    if record.get("model_version") is not None:
        values["model_version"] = _text(record["model_version"], "model_version")
    approach = record.get("approach")
    if approach is not None:
        if approach not in APPROACHES:
            raise _Bad("approach", f"must be one of {', '.join(APPROACHES)}, got {approach!r}")
        values["approach"] = approach
    if record.get("width_at_close_m") is not None:
        values["width_at_close_m"] = _number(record["width_at_close_m"], "width_at_close_m", 0.0, 1.0)
    for key in ("attempt", "cycle"):
        if record.get(key) is not None:
            values[key] = _id(record[key], key)
    extra = {k: v for k, v in record.items() if k not in KNOWN}
    return PickRecord(**values, extra=extra)


class PickLogRefused(BinpickError):
    """A pick log refused whole: not a regular file, over :data:`MAX_LOG_BYTES` or
    :data:`MAX_LOG_LINES`, changed while read; one line naming the file."""


def open_pick_log(path: Path | str) -> IO[bytes]:
    """The pick log at ``path`` opened for reading (binary), never blocking: a FIFO, device, socket
    or folder is refused before it is opened (:func:`store.readers.common.check_regular_file`, the
    scene readers' rule, with :data:`MAX_LOG_BYTES`), and the opened file is checked again
    (opened with ``O_NONBLOCK``: a path swapped for a FIFO in between does not block either).

    Raises :class:`store.errors.NotFoundError` for a missing file, else :class:`PickLogRefused`."""
    path = Path(path)
    try:
        check_regular_file(path, MAX_LOG_BYTES)
    except SceneFormatError as error:
        if not path.exists():
            raise NotFoundError(f"{path}: no such pick log") from None
        raise PickLogRefused(str(error)) from None
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as error:
        raise PickLogRefused(f"{path}: cannot read the pick log ({error.strerror})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise PickLogRefused(f"{path}: is no longer a regular file (replaced while being opened)")
    return os.fdopen(fd, "rb")


def check_pick_log(path: Path | str) -> None:
    """Refuse ``path`` as a pick log unless :func:`open_pick_log` would open it (a regular file
    within :data:`MAX_LOG_BYTES`), reading nothing: for a command that checks its inputs before it
    creates anything (``serve --picks``, ``picks import``)."""
    with open_pick_log(path):
        pass


_BREAK = re.compile(rb"\r\n|\r|\n")


def read_lines(fh: IO[bytes], name: str, end: int | None = None, digest: Any = None) -> Iterator[bytes | None]:
    """The lines of an open log, as ``bytes.splitlines`` splits them (``\\n``, ``\\r\\n``, ``\\r``),
    read in blocks of :data:`BLOCK_BYTES`; a line over :data:`MAX_LINE_BYTES` comes as None (its
    bytes skipped, never held). Stops after ``end`` bytes when given; ``digest`` (a ``hashlib``
    object) is fed every byte read. Over :data:`MAX_LOG_BYTES` bytes or :data:`MAX_LOG_LINES`
    lines: :class:`PickLogRefused`."""
    total = lines = 0
    held = b""
    too_long = False  # the line being read is over the cap: its bytes are dropped
    while True:
        want = BLOCK_BYTES if end is None else min(BLOCK_BYTES, end - total)
        block = fh.read(want) if want > 0 else b""
        total += len(block)
        if total > MAX_LOG_BYTES:
            raise PickLogRefused(f"{name}: more than the {MAX_LOG_BYTES:,} bytes binpick reads from one pick log")
        if digest is not None:
            digest.update(block)
        held += block
        start = 0
        for found in _BREAK.finditer(held):
            if block and found.end() == len(held) and found.group() == b"\r":
                break  # a \r ending the block may be half of a \r\n: wait for the next block
            lines += 1
            if lines > MAX_LOG_LINES:
                raise PickLogRefused(f"{name}: more than the {MAX_LOG_LINES:,} lines binpick reads from one pick log")
            line = held[start : found.start()]
            yield None if too_long or len(line) > MAX_LINE_BYTES else line
            too_long, start = False, found.end()
        held = held[start:]
        waiting = held.endswith(b"\r")  # a trailing \r is the line's break: kept
        if len(held) - waiting > MAX_LINE_BYTES:
            too_long, held = True, held[-1:] if waiting else b""
        if not block:
            if held or too_long:
                if lines + 1 > MAX_LOG_LINES:
                    raise PickLogRefused(
                        f"{name}: more than the {MAX_LOG_LINES:,} lines binpick reads from one pick log"
                    )
                yield None if too_long else held
            return


def _decode(line: str | bytes | None, number: int) -> str:
    if line is None:
        raise _Bad(None, f"longer than {MAX_LINE_BYTES:,} bytes, the most a pick-log line may have")
    if isinstance(line, bytes):
        try:
            return line.decode("utf-8-sig" if number == 1 else "utf-8")
        except UnicodeDecodeError as error:
            raise _Bad(None, f"not UTF-8 text (byte {error.start + 1})") from None
    return line


class _OutOfRange:
    """A number a line holds that no float64 / int64 holds (its JSON text kept for the message);
    ``made`` counts them, so a line is searched for one only when its decoding made one."""

    made = 0

    def __init__(self, text: str, problem: str) -> None:
        self.text, self.problem = text, problem
        _OutOfRange.made += 1


def _int(text: str) -> int | _OutOfRange:
    digits = len(text.lstrip("-"))
    if digits > 19 or abs(value := int(text)) > MAX_INT:  # never converts Python's over-4300-digit ints
        shown = text if digits <= 24 else f"an integer of {digits:,} digits"
        return _OutOfRange(text, f"{shown} is outside the 64-bit integer range (±{MAX_INT})")
    return value


def _float(text: str) -> float | _OutOfRange:
    value = float(text)
    if not math.isfinite(value):
        shown = text if len(text) <= 24 else f"a {len(text):,}-character number"
        return _OutOfRange(text, f"{shown} is not a finite number (it overflows a 64-bit float)")
    return value


def _first_out_of_range(decoded: Any) -> tuple[str | None, _OutOfRange] | None:
    """(the key path, e.g. ``sizes[2].x``, and the number) of the first out-of-range number that
    ``decoded`` keeps (depth first, in the line's order), or None; never recursive."""
    stack: list[tuple[str | None, Any]] = [(None, decoded)]
    while stack:
        where, value = stack.pop()
        if isinstance(value, _OutOfRange):
            return where, value
        if isinstance(value, dict):
            items = [(k if where is None else f"{where}.{k}", v) for k, v in value.items()]
        elif isinstance(value, list):
            items = [(f"{where or ''}[{i}]", v) for i, v in enumerate(value)]
        else:
            continue
        stack.extend(reversed(items))
    return None


def parse_line(line: str | bytes | None, number: int, name: str) -> PickRecord | None:
    """One line of a log (None: a line over :data:`MAX_LINE_BYTES`) checked: its record, None for
    a blank line; raises :class:`PickLogError` naming ``name``, the line and the field."""
    try:
        return _parse_line(line, number)
    except _Bad as error:
        raise PickLogError(name, number, error.field, error.problem) from None


def _parse_line(line: str | bytes | None, number: int) -> PickRecord | None:
    text = _decode(line, number)
    if not text.strip():
        return None
    made = _OutOfRange.made
    try:
        decoded = _DECODER.decode(text)
    except json.JSONDecodeError as error:
        raise _Bad(None, f"not valid JSON ({error.msg} at column {error.colno})") from None
    except RecursionError:
        raise _Bad(None, "not valid JSON (nested too deeply)") from None
    found = _first_out_of_range(decoded) if _OutOfRange.made != made else None
    if found is not None:  # a number overwritten by a repeated key is not kept, and not found here
        raise _Bad(found[0], found[1].problem)
    return parse_record(decoded)


def _reject_constant(name: str) -> Any:
    raise _Bad(None, f"not valid JSON ({name} is not a JSON number)")


_DECODER = json.JSONDecoder(parse_constant=_reject_constant, parse_int=_int, parse_float=_float)


def check_lines(
    lines: Iterable[str] | Iterable[bytes] | Iterable[bytes | None], name: str
) -> tuple[list[tuple[int, PickRecord]], list[PickLogError]]:
    """Every line checked: (the good records with their line numbers, one error per bad line)."""
    good: list[tuple[int, PickRecord]] = []
    bad: list[PickLogError] = []
    for number, line in enumerate(lines, start=1):
        try:
            record = parse_line(line, number, name)
        except PickLogError as error:
            bad.append(error)
            continue
        if record is not None:
            good.append((number, record))
    return good, bad


def parse_lines(lines: Iterable[str] | Iterable[bytes] | Iterable[bytes | None], name: str) -> list[PickRecord]:
    """All records, or :class:`PickLogError` for the first bad line (all or nothing)."""
    records = (parse_line(line, number, name) for number, line in enumerate(lines, start=1))
    return [r for r in records if r is not None]


def read_pick_log(path: Path | str) -> list[PickRecord]:
    """Every record of the log at ``path`` (all or nothing), read by :func:`open_pick_log` and
    :func:`read_lines` (regular files within the bounds only)."""
    with open_pick_log(path) as fh:
        return parse_lines(read_lines(fh, str(path)), str(path))


def write_pick_log(path: Path | str, records: Sequence[PickRecord]) -> None:
    """Write ``records`` to ``path`` atomically, one line each."""
    from store.write import atomic_paths

    path = Path(path)
    with atomic_paths([path]) as (temp,):
        temp.write_text("".join(r.line() + "\n" for r in records), encoding="utf-8")


def append_pick_lines(path: Path | str, records: Sequence[PickRecord]) -> None:
    """Append ``records`` to the log at ``path`` (one write, flushed), for logs that grow as a run goes."""
    with open(path, "a", encoding="utf-8") as fh:
        fh.write("".join(r.line() + "\n" for r in records))
        fh.flush()
