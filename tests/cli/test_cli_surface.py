"""The CLI surface script: tyro help parsed into flags and defaults, JSON key trees, the diff."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.cli import cli_surface
from tests.conftest import ROOT

HELP = """\
usage: binpick x [-h] [OPTIONS]

╭─ options ───────────────────────────────────────────╮
│ -h, --help        show this help message and exit   │
│ --db PATH         The database file. (required)     │
│ --top INT         How many grasps to print (K).     │
│                   (default: 5)                      │
│ --bin-from-ground-truth, --no-bin-from-ground-truth │
│                   Sample inside the rim;            │
│                   --no-bin-from-ground-truth the    │
│                   whole image. (default: True)      │
╰─────────────────────────────────────────────────────╯
╭─ check options ─────────────────────────────────────╮
│ --check.max-hits INT                                │
│                   Cells that may be hit. (default:  │
│                   0)                                │
╰─────────────────────────────────────────────────────╯
"""


def test_help_options_reads_flags_defaults_and_wrapped_lines() -> None:
    options = cli_surface.help_options(HELP)
    assert options == {
        "--help": "",
        "--db": "(required)",
        "--top": "(default: 5)",
        "--bin-from-ground-truth": "(default: True)",
        "--no-bin-from-ground-truth": "(default: True)",
        "--check.max-hits": "(default: 0)",
    }


def test_key_tree_merges_list_items_and_keeps_types() -> None:
    tree = cli_surface.key_tree({"b": [{"x": 1}, {"y": None}], "a": "s", "n": None})
    assert tree == {"a": "str", "b": [{"x": "int", "y": "null"}], "n": "null"}
    assert cli_surface.key_tree([1, 2.5]) == ["int|float"]


def _surface(options: dict[str, dict[str, str]], trees: dict[str, object]) -> dict:
    return {
        "help": {name: "" for name in options},
        "options": options,
        "json": {name: {"rc": 0, "tree": tree, "stderr": ""} for name, tree in trees.items()},
    }


def test_diff_names_a_gone_flag_a_moved_default_and_a_new_key() -> None:
    base = _surface({"serve": {"--db": "(default: a)", "--port": "(default: 1)"}}, {"stats": {"a": "int"}})
    new = _surface({"serve": {"--db": "(default: b)"}}, {"stats": {"a": "int", "b": "str"}})
    problems = cli_surface.diff(base, new)
    assert "serve: flag --port is gone" in problems
    assert "serve: --db default '(default: a)' -> '(default: b)'" in problems
    assert any(p.startswith("json stats: key tree differs: /b only in new") for p in problems)
    assert cli_surface.diff(base, base) == []


@pytest.mark.slow
def test_every_command_keeps_the_flags_and_defaults_of_the_snapshot(tmp_path: Path) -> None:
    """Flags and defaults of every command equal ``surface_snapshot.json`` (made on the commit before
    the issue-28 restructuring; regenerate with ``python -m tests.cli.cli_surface dump --no-json``
    only for an intended change of the command line)."""
    snapshot = json.loads((Path(__file__).parent / "surface_snapshot.json").read_text())
    now = cli_surface.dump(ROOT, ROOT / "sample_scenes", with_json=False)
    assert cli_surface.diff({**snapshot, "json": {}}, {**now, "json": {}}) == []
