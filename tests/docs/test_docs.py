"""The documentation: a short README whose links resolve, and the CLI reference generated from ``--help``.

The site itself is built strictly by ``./run tests`` (and ``./run docs``) before pytest runs: a broken
link, anchor or nav entry fails it there.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from cli.main import COMMANDS

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"


def _hook():
    spec = importlib.util.spec_from_file_location("cli_reference", ROOT / "docs" / "hooks" / "cli_reference.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_is_a_guide_of_at_most_250_lines():
    assert len(README.read_text().splitlines()) <= 250


def test_every_relative_link_of_the_readme_names_a_file_of_the_checkout():
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text())
    relative = [target for target in targets if "://" not in target]
    assert "docs/guide/labelling.md" in relative
    assert [target for target in relative if not (ROOT / target).exists()] == []


def test_subcommands_are_read_from_the_usage_line_only():
    hook = _hook()
    group = "usage: binpick db [-h] {init,stats,import-labels}\n\n│ --x {None}|PATH  text {a,b} │\n"
    assert hook.subcommands(group) == ["init", "stats", "import-labels"]
    assert hook.subcommands("usage: binpick serve [-h] [OPTIONS]\n\n│ --model {None}|PATH │\n") == []


def test_checkout_paths_become_relative_and_boxes_stay_aligned():
    hook = _hook()
    line = f"│ (default: {hook.ROOT}/sample_scenes/gripper.toml)   │"
    (fixed,) = hook.relative_paths(line).splitlines()
    assert fixed.startswith("│ (default: sample_scenes/gripper.toml)") and fixed.endswith("   │")
    assert len(fixed) == len(line)


def test_a_group_page_holds_the_help_of_every_subcommand():
    page = _hook().command_page("db", COMMANDS["db"][1])
    assert page.startswith("# binpick db\n")
    for sub in ("init", "stats", "relink", "import-labels", "export-labels", "label-from-ground-truth"):
        assert f"\n## binpick db {sub}\n" in page
        assert f"$ binpick db {sub} --help\nusage: binpick db {sub} " in page
    assert "--target INT" in page  # a flag of `db stats`, as its --help prints it


def test_the_nav_section_gets_one_page_per_command_in_the_entry_points_order():
    nav = [{"Home": "index.md"}, {"CLI reference": ["cli/index.md"]}]
    config = _hook().on_config({"nav": nav})
    pages = config["nav"][1]["CLI reference"]
    assert pages[0] == "cli/index.md"
    assert pages[1:] == [{f"binpick {name}": f"cli/{name}.md"} for name in COMMANDS]


@pytest.mark.slow
def test_every_command_gets_a_generated_page_from_its_own_help():
    from mkdocs.config import load_config
    from mkdocs.structure.files import Files

    config = load_config(str(ROOT / "mkdocs.yml"))
    files = config.plugins.on_files(Files([]), config=config)  # the hook, as mkdocs calls it
    generated = {file.src_uri: file.content_string for file in files}
    pages = ["cli/index.md", *(f"cli/{name}.md" for name in COMMANDS), "reference/evaluate-rows.md"]
    assert sorted(generated) == sorted(pages)
    for name in COMMANDS:
        assert f"$ binpick {name} --help\nusage: binpick {name} " in generated[f"cli/{name}.md"]
    assert "\n## binpick picks import\n" in generated["cli/picks.md"]
    assert all(str(ROOT) not in text for text in generated.values())
    rows = generated["reference/evaluate-rows.md"]  # the row schema, from the row records
    assert "## `attempt`" in rows and "| `chosen_feasible` |" in rows


def test_run_tests_builds_the_docs_strictly_before_pytest():
    run = (ROOT / "run").read_text()
    assert '"$VENV/bin/mkdocs" build --strict' in run
    tests = run[run.index("    tests | test)") :]
    assert tests.index('log "docs"') < tests.index('log "pytest"')
    assert "--quiet" not in tests  # mkdocs --quiet hides the warnings --strict counts
    mkdocs = (ROOT / "mkdocs.yml").read_text()
    assert "font: false" in mkdocs and "docs/hooks/cli_reference.py" in mkdocs
