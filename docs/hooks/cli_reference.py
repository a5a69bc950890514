"""mkdocs hook: the CLI reference pages, generated at build time from each command's own ``--help``.

For every command of :data:`cli.main.COMMANDS` it runs ``python -m cli.main NAME --help`` (and
``NAME SUB --help`` for each subcommand its usage line lists, e.g. ``db init``) in the checkout,
with a fixed terminal width (``COLUMNS=100``) and no colour, and adds ``cli/index.md`` and
``cli/NAME.md`` to the site as generated files; the nav section ``CLI reference`` is filled with
them. Nothing is written into ``docs/``. A command whose ``--help`` fails fails the build.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COLUMNS = 100
NAV_SECTION = "CLI reference"
#: the usage line's subcommand choices: ``usage: binpick db [-h] {init,stats,...}``
_CHOICES = re.compile(r"\{([a-z0-9][a-z0-9,-]*)\}")


def _commands() -> dict[str, tuple[str, str]]:
    """``{name: (module, one-line help)}`` as the ``binpick`` entry point knows them."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from cli.main import COMMANDS

    return COMMANDS


def run_help(args: list[str]) -> str:
    """The text ``binpick ARGS... --help`` prints at ``COLUMNS`` columns, checkout paths made relative."""
    env = {**os.environ, "COLUMNS": str(COLUMNS), "NO_COLOR": "1", "TERM": "dumb", "OMP_NUM_THREADS": "1"}
    env.pop("FORCE_COLOR", None)
    result = subprocess.run(
        [sys.executable, "-m", "cli.main", *args, "--help"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    if result.returncode != 0:
        raise RuntimeError(f"binpick {' '.join(args)} --help: exit status {result.returncode}\n{result.stderr}")
    return relative_paths(result.stdout.rstrip() + "\n")


def relative_paths(text: str) -> str:
    """``text`` with the checkout's absolute path dropped (``/abs/checkout/sample_scenes`` -> ``sample_scenes``).

    A box line that gets shorter is padded before its right border, so tyro's boxes stay aligned.
    """
    prefix = f"{ROOT}{os.sep}"
    lines = []
    for line in text.splitlines():
        if prefix in line:
            shorter = line.replace(prefix, "")
            pad = " " * (len(line) - len(shorter))
            line = shorter[:-1] + pad + shorter[-1] if shorter.endswith("│") else shorter
        lines.append(line)
    return "\n".join(lines) + "\n"


def subcommands(help_text: str) -> list[str]:
    """The subcommands a help text's usage line offers (``[]`` for a command without any)."""
    usage = help_text.lstrip().split("\n\n", 1)[0]
    match = _CHOICES.search(usage)
    return match[1].split(",") if match else []


def _block(args: list[str], text: str) -> str:
    return f"```text\n$ {' '.join(['binpick', *args, '--help'])}\n{text}```\n"


def command_page(name: str, summary: str) -> str:
    """The markdown of ``cli/NAME.md``: the command's help, then each subcommand's (one level deep or more)."""
    text = run_help([name])
    parts = [f"# binpick {name}\n", f"{summary}\n", _generated_note(), _block([name], text)]
    pending = [[name, sub] for sub in subcommands(text)]
    while pending:
        args = pending.pop(0)
        sub_text = run_help(args)
        parts += [f"\n{'#' * len(args)} binpick {' '.join(args)}\n", _block(args, sub_text)]
        pending += [[*args, sub] for sub in subcommands(sub_text)]
    return "\n".join(parts)


def index_page(commands: dict[str, tuple[str, str]]) -> str:
    """The markdown of ``cli/index.md``: ``binpick --help`` and a table linking every command's page."""
    rows = "\n".join(f"| [`binpick {name}`]({name}.md) | {summary} |" for name, (_, summary) in commands.items())
    return "\n".join([
        "# CLI reference\n",
        "One `binpick` console script with a subcommand per task; each page below is the command's own "
        "`--help`.\n",
        _generated_note(),
        "| command | what it does |\n|---|---|\n" + rows + "\n",
        _block([], run_help([])),
    ])  # fmt: skip


def _generated_note() -> str:
    return (
        f"*Generated when the site is built, from the command's own `--help` (`COLUMNS={COLUMNS}`); "
        "`./run binpick COMMAND --help` prints the same.*\n"
    )


def on_config(config):
    """Fill the nav section ``CLI reference`` with the generated pages, in ``COMMANDS`` order."""
    pages = ["cli/index.md"] + [{f"binpick {name}": f"cli/{name}.md"} for name in _commands()]
    for entry in config["nav"] or []:
        if isinstance(entry, dict) and NAV_SECTION in entry:
            entry[NAV_SECTION] = pages
    return config


def on_files(files, config):
    """Add ``cli/index.md`` and one ``cli/NAME.md`` per command as generated files."""
    from mkdocs.structure.files import File

    commands = _commands()
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:  # each page waits on subprocesses
        index = pool.submit(index_page, commands)
        pages = {name: pool.submit(command_page, name, summary) for name, (_, summary) in commands.items()}
        files.append(File.generated(config, "cli/index.md", content=index.result()))
        for name, page in pages.items():
            files.append(File.generated(config, f"cli/{name}.md", content=page.result()))
    return files
