"""The command line's surface, dumped and diffed: every command's flags with their defaults, its
``--help`` text, and the key trees of its ``--json`` output on fixed inputs.

Used to show that a refactor changed no flag, default or JSON key (issue 28)::

    python -m tests.cli.cli_surface dump --root /tmp/base > base.json   # a checkout of main
    python -m tests.cli.cli_surface dump --root . > new.json
    python -m tests.cli.cli_surface diff base.json new.json               # exit 1 on a difference

``dump`` runs ``python -m cli.main`` with the checkout at ``--root`` as working directory (so that
checkout's packages are imported, whatever the environment has installed) and a fixed terminal
width, in a temporary folder for every file the commands write. ``diff`` compares flags, defaults
and key trees exactly and prints the help texts' differences as information (help wording may be
mended; flags and defaults may not change).
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

#: the terminal width the help is rendered at (tyro wraps to it).
COLUMNS = 100
BOX = "│╭╮╰╯─"
#: option lines of tyro's help: two spaces of the box, then one or more flags.
OPTION = re.compile(r"^ (-\w, )?--?\w")
DEFAULT = re.compile(r"\((?:default|fixed to|required)[^)]*\)|\(required\)")
TOP_COMMANDS = (
    "inspect",
    "sample",
    "predict",
    "train",
    "evaluate-sim",
    "synth",
    "dataset",
    "db",
    "retrain",
    "report",
    "export",
    "picks",
    "serve",
    "bench",
)
NESTED = {
    "db": ("init", "stats", "relink", "import-labels", "export-labels", "label-from-ground-truth"),
    "picks": ("import", "stats"),
}


def run_cli(root: Path, args: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    """``binpick ARGS`` with ``root``'s packages, in ``cwd``; stdout and stderr captured."""
    env = dict(os.environ, COLUMNS=str(COLUMNS), PYTHONPATH=str(root), NO_COLOR="1", TERM="dumb")
    code = "import sys; from cli.main import main; sys.exit(main())"
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def help_options(text: str) -> dict[str, str]:
    """Flag -> its default's text (``(default: X)``, ``(required)``, or ``""``) from tyro's help."""
    options: dict[str, str] = {}
    current: list[str] = []

    def close() -> None:
        if current:
            flags = re.findall(r"(?<![\w-])(--?\w[\w.:-]*)", current[0].split("  ")[0])
            found = DEFAULT.findall(" ".join(current))
            for flag in flags:
                options[flag] = found[-1] if found else ""
            current.clear()

    for raw in text.splitlines():
        inner = raw.strip()
        if not inner or inner[0] in "╭╰" or inner.startswith("usage:"):
            close()
            continue
        inner = inner.removeprefix("│").removesuffix("│").rstrip()
        if OPTION.match(inner) and not inner.startswith("  "):
            close()
            current.append(inner.strip())
        elif current:
            current.append(inner.strip())
    close()
    options.pop("-h", None)
    return options


def key_tree(value: Any) -> Any:
    """The structure of a JSON value: dict keys kept, lists as the union of their items' trees."""
    if isinstance(value, dict):
        return {key: key_tree(item) for key, item in sorted(value.items())}
    if isinstance(value, list):
        merged: Any = None
        for item in value:
            merged = _merge(merged, key_tree(item))
        return [merged]
    return "null" if value is None else type(value).__name__


def _merge(a: Any, b: Any) -> Any:
    if a is None or b is None:  # a key that one item lacks
        return b if a is None else a
    if isinstance(a, dict) and isinstance(b, dict):
        return {key: _merge(a.get(key), b.get(key)) for key in sorted(a.keys() | b.keys())}
    return a if a == b else f"{a}|{b}"


def json_scenarios(scenes: Path) -> list[tuple[str, list[str]]]:
    """(name, argv) of cheap ``--json`` runs on the sample scenes; ``{tmp}`` is the work folder."""
    tee = str(scenes / "tee-00000.tif")
    return [
        ("inspect", ["inspect", tee, "--json"]),
        ("sample", ["sample", tee, "--json"]),
        ("predict", ["predict", tee, "--json", "--top", "3"]),
        ("db init", ["db", "init", "--db", "{tmp}/a.db"]),
        ("db stats", ["db", "stats", "--db", "{tmp}/a.db", "--json"]),
        ("db label-from-ground-truth", ["db", "label-from-ground-truth", tee, "--db", "{tmp}/a.db", "--json"]),
        ("db stats labelled", ["db", "stats", "--db", "{tmp}/a.db", "--json"]),
        ("picks import", ["picks", "import", str(scenes / "picks.jsonl"), "--db", "{tmp}/a.db", "--json"]),
        ("picks stats", ["picks", "stats", "--db", "{tmp}/a.db", "--json"]),
        ("export", ["export", "--db", "{tmp}/a.db", "--out", "{tmp}/crops", "--source", "synthetic", "--json"]),
        (
            "evaluate-sim",
            [
                "evaluate-sim",
                "--json",
                "--parts",
                "tee",
                "--heaps",
                "1",
                "--max-attempts",
                "2",
                "--quiet",
                "--rows",
                "{tmp}/rows.jsonl",
            ],
        ),
    ]


def dump(root: Path, scenes: Path, with_json: bool) -> dict[str, Any]:
    """The surface of the checkout at ``root``: {"help": {cmd: text}, "options": {cmd: {flag: default}},
    "json": {scenario: {"rc", "tree"}}}."""
    surface: dict[str, Any] = {"help": {}, "options": {}, "json": {}}
    with tempfile.TemporaryDirectory() as tmp:
        commands = [[name] for name in TOP_COMMANDS] + [[g, s] for g, subs in NESTED.items() for s in subs]
        for argv in commands:
            done = run_cli(root, [*argv, "--help"], Path(tmp))
            name = " ".join(argv)
            text = done.stdout.replace(str(root), "<root>")  # a default path inside the checkout
            surface["help"][name] = text
            surface["options"][name] = help_options(text)
        if with_json:
            for name, argv in json_scenarios(scenes):
                done = run_cli(root, [a.replace("{tmp}", tmp) for a in argv], Path(tmp))
                out = done.stdout.replace(tmp, "{tmp}").replace(str(root), "<root>")  # keys may be paths
                try:
                    tree = key_tree(json.loads(out)) if out.strip() else None
                except json.JSONDecodeError:
                    tree = "not json: " + out[:200]
                surface["json"][name] = {"rc": done.returncode, "tree": tree, "stderr": done.stderr[-300:]}
    return surface


def diff(base: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Differences that matter (flags, defaults, JSON trees, exit codes); help wording is printed apart."""
    problems: list[str] = []
    for name in sorted(base["options"].keys() | new["options"].keys()):
        old, now = base["options"].get(name, {}), new["options"].get(name, {})
        for flag in sorted(old.keys() | now.keys()):
            if flag not in now:
                problems.append(f"{name}: flag {flag} is gone")
            elif flag not in old:
                problems.append(f"{name}: flag {flag} is new")
            elif old[flag] != now[flag]:
                problems.append(f"{name}: {flag} default {old[flag]!r} -> {now[flag]!r}")
    for name in sorted(base["json"].keys() | new["json"].keys()):
        old, now = base["json"].get(name), new["json"].get(name)
        if old is None or now is None:
            problems.append(f"json {name}: only in {'new' if old is None else 'base'}")
        elif old["rc"] != now["rc"]:
            problems.append(f"json {name}: exit {old['rc']} -> {now['rc']} ({now['stderr'].strip()[-200:]})")
        elif old["tree"] != now["tree"]:
            problems.append(f"json {name}: key tree differs: {_tree_diff(old['tree'], now['tree'])}")
    return problems


def _tree_diff(a: Any, b: Any, path: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(a.keys() | b.keys()):
            if key not in a or key not in b:
                return f"{path}/{key} only in {'new' if key not in a else 'base'}"
            if a[key] != b[key]:
                return _tree_diff(a[key], b[key], f"{path}/{key}")
    if isinstance(a, list) and isinstance(b, list) and a and b:
        return _tree_diff(a[0], b[0], f"{path}[]")
    return f"{path}: {a!r} -> {b!r}"


def help_text_diff(base: dict[str, Any], new: dict[str, Any]) -> str:
    """A unified diff of the help texts (information only)."""
    chunks = []
    for name in sorted(base["help"]):
        old, now = base["help"][name].splitlines(), new["help"].get(name, "").splitlines()
        chunks += difflib.unified_diff(old, now, f"base {name}", f"new {name}", lineterm="", n=0)
    return "\n".join(chunks)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="action", required=True)
    d = sub.add_parser("dump", help="print the surface of a checkout as JSON")
    d.add_argument("--root", type=Path, default=Path("."), help="the checkout whose packages to run")
    d.add_argument("--scenes", type=Path, default=None, help="sample scenes (default: ROOT/sample_scenes)")
    d.add_argument("--no-json", action="store_true", help="flags and help only (seconds instead of minutes)")
    c = sub.add_parser("diff", help="compare two dumps; exit 1 when flags, defaults or JSON trees differ")
    c.add_argument("base", type=Path)
    c.add_argument("new", type=Path)
    c.add_argument("--help-text", action="store_true", help="also print the help texts' differences")
    args = parser.parse_args(argv)
    if args.action == "dump":
        root = args.root.resolve()
        json.dump(dump(root, (args.scenes or root / "sample_scenes").resolve(), not args.no_json), sys.stdout, indent=1)
        return 0
    base, new = (json.loads(p.read_text()) for p in (args.base, args.new))
    problems = diff(base, new)
    if args.help_text:
        print(help_text_diff(base, new))
    print("\n".join(problems) if problems else "same flags, defaults and --json key trees")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
