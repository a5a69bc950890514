"""The rows of an evaluate-sim run, one typed record per kind, and the rows file.

A rows file (``--rows``) holds one JSON object per line: a :class:`ConfigRow` first, then per
heap, as it finishes, its :class:`StateRow` / :class:`AttemptRow` lines in the order they
happened and one :class:`HeapRow`. These records are the schema's one definition: each field's
docstring says what it means, :func:`schema_markdown` renders them as a page
(``docs/reference/evaluate-rows.md``). A field with the default None is optional: absent from
the JSON object where it is None (the feature that writes it was off, or the file is older than
the field); ``to_dict(from_dict(obj)) == obj`` for every line of every rows file written so far.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from store.errors import ConfigError


def _optional(f: dataclasses.Field[Any]) -> bool:
    """Whether a record's field may be absent from its JSON object (its default is None)."""
    return f.default is None


@dataclass(kw_only=True)
class Record:
    """A row of one ``kind`` (:data:`KIND`); ``to_dict`` gives its JSON object, key order included."""

    KIND: ClassVar[str] = ""

    def to_dict(self) -> dict[str, Any]:
        """The row's JSON object: ``kind``, then the fields in order, optional ones left out where None."""
        out: dict[str, Any] = {"kind": self.KIND}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (value is None and _optional(f)):
                out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, obj: dict[str, Any]) -> Any:
        """The record of a row's JSON object (its ``kind`` must be this record's; values kept as they are)."""
        if obj.get("kind") != cls.KIND:
            raise ConfigError(f"not a {cls.KIND} row: kind {obj.get('kind')!r}")
        fields = dataclasses.fields(cls)
        unknown = sorted(set(obj) - {f.name for f in fields} - {"kind"})
        if unknown:
            raise ConfigError(f"{cls.KIND} row: unknown keys {', '.join(unknown)}")
        missing = sorted(f.name for f in fields if not _optional(f) and f.name not in obj)
        if missing:
            raise ConfigError(f"{cls.KIND} row: missing keys {', '.join(missing)}")
        return cls(**{k: v for k, v in obj.items() if k != "kind"})


@dataclass(kw_only=True)
class ConfigRow(Record):
    """The first line of a rows file: the settings a run resuming it must share
    (:meth:`sim.evaluate.config.EvaluateConfig.run_key`), the model and the gripper. The switches
    and their settings are absent where off, so older files resume."""

    KIND: ClassVar[str] = "config"
    parts: list[str]
    """The parts, in ``--parts`` order (a part's heaps depend on its place)."""
    max_failures: int
    """Consecutive failures that end a heap."""
    max_attempts: int
    """Attempts per heap at most (0: no limit)."""
    seed: int
    """Base seed of the held-out heaps."""
    count_min: int
    """Parts per heap, at least."""
    count_max: int
    """Parts per heap, at most."""
    max_candidates: int
    """The candidate sampler's cap per state."""
    ceilings: bool
    """Every candidate of every state labelled (the ceilings)."""
    collision_check: bool | None = None
    """True: the observed-depth collision check orders the arms."""
    turn_approach: bool | None = None
    """True: blocked predicted approaches turned about the stroke."""
    vertical_fallback: bool | None = None
    """True: the 6-DoF arm comes straight down where only its approach is blocked."""
    shake_when_blocked: bool | None = None
    """True: the bin is shaken when the 6-DoF arm has nothing free."""
    max_shakes: int | None = None
    """With shaking: shakes in a row without a pick that end a heap."""
    shake_speed_m_s: float | None = None
    """With shaking: each part's kick speed (m/s)."""
    shake_spin_rad_s: float | None = None
    """With shaking: each part's spin, at most (rad/s)."""
    min_score: float | None = None
    """With shaking: candidates scored below it are not free (0-1)."""
    check: dict[str, Any] | None = None
    """With the check: its settings (:class:`model.collision.CollisionCheckConfig`, lengths in metres)."""
    model: str
    """The checkpoint folder (the label ``model/default`` for the committed default without ``--model``)."""
    gripper: str
    """The gripper's name."""


@dataclass(kw_only=True)
class StateRow(Record):
    """One heap state: the heap as it lies, captured, its candidates sampled and scored."""

    KIND: ClassVar[str] = "state"
    part: str
    """The part's name."""
    heap: int
    """The heap's index (0-based, per part)."""
    state: int
    """The state's index within the heap (0-based)."""
    parts_in_bin: int
    """Parts left in the bin."""
    candidates: int
    """Candidates sampled inside the bin."""
    ceiling_six_dof: bool | None = None
    """With ceilings: some candidate succeeds with its best approach (by the ground truth)."""
    ceiling_four_dof: bool | None = None
    """With ceilings: some candidate succeeds straight down."""
    feasible: int | None = None
    """With ceilings: candidates feasible with their best approach."""
    feasible_6dof: int | None = None
    """With ceilings: candidates feasible by the route perpendicular to the stroke."""
    vertical_fails: int | None = None
    """With ceilings: of those, the candidates whose straight-down approach fails."""
    approach_errors: dict[str, list[float]] | None = None
    """With ceilings: per candidate with a labelled approach, the angle (degrees) between it and ``model`` (the predicted approach), ``analytic`` (the analytic direction), ``center_dot`` (the crop-centre dot's lift); ``analytic_collides``: 1 where the analytic direction collides by the ground truth, else 0."""
    turned: int | None = None
    """With turn_approach: of the best-scored 40, the approaches turned."""
    vertical_fallback: int | None = None
    """With vertical_fallback: candidates whose 6-DoF approach falls back to straight down."""
    observed_free: dict[str, int] | None = None
    """With the check: candidates free in the depth on the 6-DoF (``six``) / 4-DoF (``four``) approach."""
    confident_free: dict[str, int] | None = None
    """With min_score: of those, the ones scored at least min_score (``six``, ``four``)."""
    scene_file: str | None = None
    """With a pick log: the state's scene file in ``<log stem>_scenes/``."""
    shaken: bool | None = None
    """True: the bin was shaken after this state (no free candidate left)."""
    four_free_left: int | None = None
    """On a shaken state: free candidates the 4-DoF arm had not yet tried there."""
    wide: bool | None = None
    """In a rows file: the part is wide (``sim.parts``)."""


@dataclass(kw_only=True)
class AttemptRow(Record):
    """One attempt: the 6-DoF arm's next candidate on a state, and every arm judged on that state.
    Candidates are given as the sampler's hex id, score (0-1), width (m), centre (m, camera
    frame) and closing direction (unit, camera frame); a judgement is true (success), false
    (failure) or null (the arm was not judged), with the reason from :data:`sim.labels.REASONS`
    (or ``blocked``, ``done``, ``no_candidate``)."""

    KIND: ClassVar[str] = "attempt"
    part: str
    """The part's name."""
    heap: int
    """The heap's index."""
    state: int
    """The state's index within the heap."""
    attempt: int
    """The attempt's index within the heap (0-based)."""
    candidate: str
    """The 6-DoF arm's candidate."""
    score: float
    """Its score."""
    width_m: float
    """Its width (m)."""
    center_m: list[float] | None = None
    """Its centre (m, camera frame; absent in the oldest files)."""
    closing: list[float] | None = None
    """Its closing direction (absent in the oldest files)."""
    approach_v: list[float]
    """The 6-DoF arm's approach vector (m, camera frame, the gripper's approach length)."""
    tilt_deg: float
    """Its tilt from straight down the camera axis (degrees)."""
    six_dof: bool
    """The 6-DoF arm's verdict."""
    four_dof: bool | None
    """The 4-DoF arm's verdict (null: nothing free for it, it abstained)."""
    reason_six: str
    """The 6-DoF arm's reason."""
    reason_four: str
    """The 4-DoF arm's reason (``blocked`` where it abstained)."""
    candidate_four: str | None = None
    """The 4-DoF arm's own candidate, where it is another one."""
    score_four: float | None = None
    """Its score."""
    width_four_m: float | None = None
    """Its width (m)."""
    center_four_m: list[float] | None = None
    """Its centre (m, camera frame)."""
    closing_four: list[float] | None = None
    """Its closing direction."""
    four_dof_same: bool | None = None
    """The 6-DoF arm's candidate judged straight down (the paper's 4-DoF; absent in older files)."""
    reason_four_same: str | None = None
    """Its reason."""
    vertical_fallback: bool | None = None
    """True: the 6-DoF arm came straight down (vertical_fallback)."""
    chosen_feasible: bool | None = None
    """With ceilings: the 6-DoF arm's candidate is feasible with its best approach."""
    random: bool | None
    """The random baseline's verdict (null: not judged)."""
    reason_random: str
    """Its reason (``done``: it already succeeded on this state)."""
    topmost: bool | None
    """The topmost baseline's verdict (the candidate nearest the camera)."""
    reason_topmost: str
    """Its reason."""
    analytic: bool | None
    """The analytic baseline's verdict (the sampler's best friction margin)."""
    reason_analytic: str
    """Its reason."""
    wide: bool | None = None
    """In a rows file: the part is wide."""


@dataclass(kw_only=True)
class HeapRow(Record):
    """The last row of a heap: how it ended."""

    KIND: ClassVar[str] = "heap"
    part: str
    """The part's name."""
    heap: int
    """The heap's index."""
    parts_initial: int
    """Parts in the bin at the start."""
    removed: int
    """Parts picked out."""
    left: int
    """Parts left in the bin."""
    attempts: int
    """Attempts made."""
    states: int
    """Heap states captured."""
    stop: str
    """Why it ended: ``empty``, ``failures``, ``no_candidate``, ``max_attempts`` or ``blocked``."""
    shakes: int | None = None
    """Shakes of the bin (absent in older files)."""
    timings_s: dict[str, float]
    """Seconds spent: ``settle_s`` (MuJoCo), ``render_s``, ``state_s`` (sampling, scoring), ``ceiling_s`` (labelling), ``judge_s``."""
    wide: bool | None = None
    """In a rows file: the part is wide."""


#: the record of each row kind
RECORDS: dict[str, type[Record]] = {r.KIND: r for r in (ConfigRow, StateRow, AttemptRow, HeapRow)}


def parse_row(obj: dict[str, Any]) -> Record:
    """The typed record of one row's JSON object."""
    record = RECORDS.get(obj.get("kind", ""))
    if record is None:
        raise ConfigError(f"not an evaluate-sim row: kind {obj.get('kind')!r}")
    return record.from_dict(obj)


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows (JSON objects) of a rows file; an incomplete last line (an interrupted write) is ignored."""
    rows = []
    lines = path.read_text(encoding="utf-8").splitlines() if path.exists() else []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if number == len(lines):
                break
            raise ConfigError(f"{path}:{number}: not a rows line (not JSON)") from None
    return rows


def read_records(path: Path) -> list[Record]:
    """The rows of a rows file as typed records (:func:`read_rows`, each through :func:`parse_row`)."""
    return [parse_row(r) for r in read_rows(path)]


_JSON_TYPES = {"str": "string", "int": "integer", "float": "number", "bool": "boolean", "None": "null",
               "list[float]": "array of numbers", "list[str]": "array of strings", "dict[str, int]": "object of integers",
               "dict[str, float]": "object of numbers", "dict[str, list[float]]": "object of arrays of numbers",
               "dict[str, Any]": "object"}  # fmt: skip


def _json_type(f: dataclasses.Field[Any]) -> str:
    """A field's JSON type, as the schema page gives it."""
    names = [t.strip() for t in str(f.type).split("|")]
    if _optional(f):
        names = [t for t in names if t != "None"]
    text = " or ".join(_JSON_TYPES.get(t, t) for t in names)
    return f"{text}, optional" if _optional(f) else text


def field_docs(record: type[Record]) -> dict[str, str]:
    """Each field of ``record`` and its docstring (the string right below it in the class body)."""
    body = ast.parse(textwrap.dedent(inspect.getsource(record))).body[0]
    assert isinstance(body, ast.ClassDef)
    docs = {}
    for node, after in zip(body.body, body.body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if (
                isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = after.value.value
    return docs


def _markdown(text: str) -> str:
    """Docstring text as one markdown paragraph: ``x`` and :role:`x` become `x`."""
    return re.sub(r":\w+:`~?([^`]+)`", r"`\1`", " ".join(text.split())).replace("``", "`")


def schema_markdown() -> str:
    """The row schema as a markdown page: one table per row kind (key, type, meaning)."""
    lines = ["# evaluate-sim rows", "", _markdown((__doc__ or "").split("\n\n")[1]), ""]
    for kind, record in RECORDS.items():
        docs = field_docs(record)
        lines += [f"## `{kind}`", "", _markdown(record.__doc__ or ""), ""]
        lines += ["| key | type | meaning |", "| --- | --- | --- |", f'| `kind` | string | `"{kind}"` |']
        for f in dataclasses.fields(record):
            meaning = _markdown(docs[f.name]).replace("|", "\\|")
            lines.append(f"| `{f.name}` | {_json_type(f)} | {meaning} |")
        lines.append("")
    return "\n".join(lines)
