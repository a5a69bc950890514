"""Every refusal of every writing command leaves the file tree byte-identical (issue 29, "Done when").

A table of the commands that write a file, a folder or a database, each given a set of hostile
output paths: the command's input itself, a symbolic link and a hard link to it, the database's
``-wal`` / ``-shm`` / ``-journal``, an existing database, an existing scene, a FIFO, a path under a
file, and a missing deep folder together with a bad input. Each run must exit with status 2 and one line
on stderr, and the tree (paths, link targets, modes, bytes) must be as it was before.
"""

from __future__ import annotations

import os
import shutil
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from cli.main import main
from tests.conftest import ROOT

SAMPLES = ROOT / "sample_scenes"
MODEL = ROOT / "models" / "default"


@dataclass(frozen=True)
class Command:
    """One writing command: its argv for an output path (and whether to give it a bad input), the
    input a hostile path may point at, and what it writes."""

    argv: Callable[[Path, Path, bool], list[object]]
    input: str | None  # a name in the tree, or None (the command reads no file a user names)
    suffix: str  # of a good output name ("" for folders)
    writes_database: bool = False


COMMANDS: dict[str, Command] = {
    "db export-labels": Command(
        lambda r, out, bad: ["db", "export-labels", out, "--db", r / ("bad.db" if bad else "labels.db")],
        "labels.db", ".jsonl"),
    "db import-labels": Command(
        lambda r, out, bad: ["db", "import-labels", r / ("bad.jsonl" if bad else "log.jsonl"), "--db", out],
        "log.jsonl", ".db", writes_database=True),
    "db label-from-ground-truth": Command(
        lambda r, out, bad: ["db", "label-from-ground-truth", r / ("bad.tif" if bad else "scenes/channel-00000.tif"),
                             "--db", out],
        "scenes/channel-00000.tif", ".db", writes_database=True),
    "db init": Command(lambda r, out, bad: ["db", "init", "--db", out], None, ".db", writes_database=True),
    "sample --save": Command(
        lambda r, out, bad: ["sample", r / ("bad.tif" if bad else "scenes/channel-00000.tif"), "--save", out],
        "scenes/channel-00000.tif", ".npz"),
    "sample --preview": Command(
        lambda r, out, bad: ["sample", r / ("bad.tif" if bad else "scenes/channel-00000.tif"), "--preview", out],
        "scenes/channel-00000.tif", ".png"),
    "predict --preview": Command(
        lambda r, out, bad: ["predict", r / ("bad.tif" if bad else "scenes/channel-00000.tif"), "--preview", out],
        "scenes/channel-00000.tif", ".png"),
    "inspect --preview": Command(
        lambda r, out, bad: ["inspect", r / ("bad.tif" if bad else "scenes/channel-00000.tif"), "--preview", out],
        "scenes/channel-00000.tif", ".png"),
    "report --html": Command(
        lambda r, out, bad: ["report", "--db", r / ("bad.db" if bad else "labels.db"), "--model", MODEL,
                             "--html", out],
        "labels.db", ".html"),
    "export --out": Command(
        lambda r, out, bad: ["export", "--db", r / ("bad.db" if bad else "labels.db"), "--out", out],
        "labels.db", ""),
    "retrain --out": Command(
        lambda r, out, bad: ["retrain", "--db", r / ("bad.db" if bad else "labels.db"), "--out", out, "--quiet"],
        "labels.db", ""),
    "train --out": Command(
        lambda r, out, bad: ["train", "--stage", "1", "--data", r / ("nodata" if bad else "data"), "--out", out,
                             "--quiet"],
        "data", ""),
    "synth --out": Command(
        lambda r, out, bad: ["synth", "--out", out, "--part", "nosuchpart" if bad else r / "part.ply", "--units", "m",
                             "--quiet"],
        "part.ply", ""),
    "evaluate-sim --rows": Command(
        lambda r, out, bad: ["evaluate-sim", "--gripper", r / ("bad.toml" if bad else "gripper.toml"), "--rows", out,
                             "--quiet"],
        "gripper.toml", ".jsonl"),
    "evaluate-sim --pick-log": Command(
        lambda r, out, bad: ["evaluate-sim", "--gripper", r / ("bad.toml" if bad else "gripper.toml"), "--pick-log",
                             out, "--quiet"],
        "gripper.toml", ".jsonl"),
    "dataset --out": Command(
        lambda r, out, bad: ["dataset", "--scenes", r / ("noscenes" if bad else "scenes"), "--out", out, "--quiet"],
        "scenes", ""),
    "picks import": Command(
        lambda r, out, bad: ["picks", "import", r / ("bad.jsonl" if bad else "log.jsonl"), "--db", out],
        "log.jsonl", ".db", writes_database=True),
}  # fmt: skip

HOSTILE = ("input", "symlink", "hardlink", "-wal", "-shm", "-journal", "database", "scene", "fifo", "under a file",
           "deep+bad")  # fmt: skip


def hostile_path(root: Path, command: Command, kind: str) -> Path | None:
    """The output path of a hostile ``kind`` for ``command``, or None where it does not apply."""
    if kind in ("input", "symlink", "hardlink"):
        if command.input is None or (kind == "hardlink" and (root / command.input).is_dir()):
            return None
        return root / command.input if kind == "input" else root / f"{kind}-{Path(command.input).name}"
    if kind.startswith("-"):
        return root / f"labels.db{kind}"
    if kind == "database":
        return None if command.writes_database else root / "other.db"  # updating a database is its job
    if kind == "scene":
        return root / "other.tif"
    if kind == "fifo":
        return root / f"fifo{command.suffix}"  # writing to (or reading) it would block
    if kind == "under a file":
        return root / "afile" / f"out{command.suffix}"
    return root / "new" / "a" / "b" / f"out{command.suffix}"


CASES = [
    pytest.param(name, kind, id=f"{name}|{kind}")
    for name in COMMANDS
    for kind in HOSTILE
    if not (COMMANDS[name].input is None and kind in ("input", "symlink", "hardlink"))
    and not (kind == "hardlink" and COMMANDS[name].input in ("data", "scenes"))
    and not (kind == "database" and COMMANDS[name].writes_database)
]


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """The tree every case runs in: a scene (with its sidecars), two databases, pick logs, a
    gripper, a mesh, a dataset folder, bad inputs, and links to the inputs."""
    root = tmp_path_factory.mktemp("hostile")
    (root / "scenes").mkdir()
    for name in ("channel-00000.tif", "channel-00000_calib.json", "channel-00000_left.png", "channel-00000.gt.json"):
        shutil.copy(SAMPLES / name, root / "scenes" / name)
    shutil.copy(SAMPLES / "channel-00000_top.tif", root / "other.tif")
    shutil.copy(SAMPLES / "picks.jsonl", root / "log.jsonl")
    shutil.copy(SAMPLES / "tee.gt.ply", root / "part.ply")
    shutil.copy(ROOT / "model" / "grippers" / "default.toml", root / "gripper.toml")
    (root / "data").mkdir()
    (root / "data" / "meta.json").write_text("{}\n")
    (root / "bad.jsonl").write_text("not json\n")
    (root / "bad.tif").write_bytes(b"not a tiff")
    (root / "bad.db").write_bytes(b"not a database, not empty")
    (root / "bad.toml").write_text("this is = = not toml\n")
    (root / "afile").write_text("a file, not a folder\n")
    for suffix in {command.suffix for command in COMMANDS.values()}:
        os.mkfifo(root / f"fifo{suffix}")
    for name in ("labels.db", "other.db"):
        assert main(["db", "init", "--db", str(root / name)]) == 0
    for command in COMMANDS.values():
        if command.input is None:
            continue
        target = root / command.input
        link = root / f"symlink-{target.name}"
        if not link.is_symlink():
            link.symlink_to(target)
        hard = root / f"hardlink-{target.name}"
        if target.is_file() and not hard.exists():
            os.link(target, hard)
    return root


def snapshot(root: Path) -> dict[str, tuple]:
    """Every path under ``root`` -> (kind, mode, bytes or link target)."""
    tree: dict[str, tuple] = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = Path(folder) / name
            info = os.lstat(path)
            key = str(path.relative_to(root))
            if stat.S_ISLNK(info.st_mode):
                tree[key] = ("link", os.readlink(path))
            elif stat.S_ISDIR(info.st_mode):
                tree[key] = ("folder", stat.S_IMODE(info.st_mode))
            elif stat.S_ISFIFO(info.st_mode):
                tree[key] = ("fifo", stat.S_IMODE(info.st_mode))  # never opened: it would block
            else:
                tree[key] = ("file", stat.S_IMODE(info.st_mode), path.read_bytes())
    return tree


@pytest.mark.parametrize(("name", "kind"), CASES)
def test_a_refusal_leaves_the_tree_byte_identical(root, name, kind, capsys):
    command = COMMANDS[name]
    out = hostile_path(root, command, kind)
    assert out is not None
    argv = [str(a) for a in command.argv(root, out, kind == "deep+bad")]
    before = snapshot(root)
    capsys.readouterr()
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, (argv, err)
    after = snapshot(root)
    assert sorted(set(after) ^ set(before)) == [], argv
    assert [key for key in before if before[key] != after[key]] == [], argv
