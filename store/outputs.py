"""Outputs never clobber inputs: the one rule every command that writes a file or a folder checks first.

A command describes what it will write (:class:`Output`: the flag, the path, the kind of file or
folder, what it does with one already there) and what it reads (``inputs``: files and folders;
``databases``: SQLite files it opens) and calls :func:`check_outputs` before it reads or writes
anything. The check refuses, with one :class:`OutputError` line naming the flag and the path:

- an output that is an input or a database: the same path, a symbolic link to it, a hard link
  (same ``st_dev`` / ``st_ino``), or one of SQLite's companions ``-wal`` / ``-shm`` / ``-journal``
  of a database involved (an output database's own companions count as written too) or of any
  SQLite database beside it (``X-wal`` next to a database ``X``);
- two outputs naming the same file;
- a name the kind needs a suffix for (``.png`` previews, ``.html`` reports);
- a place that cannot hold it: under a file, a missing folder where the command makes none, a
  folder where a file goes or a file where a folder goes, a FIFO or a device;
- an existing file the command does not replace, or one of another kind than it writes (a
  SQLite database, a scene, a JSON sidecar ... where a PNG preview, an npz, a JSON Lines export or
  an HTML report would go; recognised by content, never by name alone), and a non-empty folder
  where a new folder goes.

:func:`scene_inputs` lists what reading scenes may open (each scene's sidecars beside it, the
files of an Ensenso file-camera folder), so a preview written as ``<stem>_left.png`` or an npz
written as ``<stem>_calib.json`` is refused as well. :func:`made_folders` makes an output's
missing folders and removes them again when the command fails afterwards; :func:`leave_no_database`
does the same for a new database and its files.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from store.errors import ConfigError, NotFoundError
from store.read import SCENE_EXTENSIONS, find_scenes
from store.readers import sidecar
from store.readers.ensenso import is_file_camera_folder

#: the first 16 bytes of every SQLite 3 database file
SQLITE_MAGIC = b"SQLite format 3\x00"
#: SQLite's companion files of a database ``X``: ``X-wal``, ``X-shm``, ``X-journal``
SQLITE_COMPANIONS = ("-wal", "-shm", "-journal")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_ZIP_MAGIC = b"PK\x03\x04"
_SCENE_MAGICS = (b"II*\x00", b"MM\x00*", b"ply\n", b"ply\r\n", b"# .PCD", b"VERSION")
#: bytes read from an existing file to tell its kind (the first JSON line of an export must fit)
_SNIFF_BYTES = 1 << 20

#: what an output is: a file of one of these kinds, a SQLite database, or a folder
Kind = Literal["png", "npz", "jsonl", "html", "database", "folder"]
#: what an output does with a file or folder already at its path: ``replace`` a file of its own
#: kind atomically, ``append`` to one, ``update`` a database, fill a folder that is ``empty`` or
#: absent, write files ``into`` a folder (existing or not)
Existing = Literal["replace", "append", "update", "empty", "into"]

_KIND_NAMES: dict[str, str] = {
    "png": "a PNG image",
    "npz": "an npz archive",
    "jsonl": "a JSON Lines file",
    "html": "an HTML page",
    "database": "a SQLite database",
    "folder": "a folder",
}
_SUFFIXES: dict[str, tuple[str, ...]] = {"png": (".png",), "html": (".html", ".htm")}


class OutputError(ConfigError):
    """An output path the command refuses to write (it would clobber an input, a database, a file
    of another kind, or cannot be written there); nothing was read or written."""


@dataclass(frozen=True)
class Output:
    """One file or folder a command writes.

    flag: how the user named it in errors (``--save``, ``FILE``, ``--out``). path: as given.
    kind: what is written. existing: what happens to a file or folder already there.
    make_parents: whether missing parent folders are made (else: refused as missing).
    """

    flag: str
    path: Path
    kind: Kind
    existing: Existing = "replace"
    make_parents: bool = True

    def written(self) -> list[Path]:
        """The paths writing this output may change: the path, and a database's companions."""
        if self.kind != "database":
            return [self.path]
        return [self.path, *companions(self.path)]


def companions(database: Path) -> list[Path]:
    """SQLite's companion files of ``database`` (``-wal``, ``-shm``, ``-journal``), beside the path
    as given and beside the file it resolves to (SQLite follows symbolic links)."""
    if not database.name:
        return []
    paths = [database.with_name(database.name + suffix) for suffix in SQLITE_COMPANIONS]
    real = Path(os.path.realpath(database))
    paths += [real.with_name(real.name + suffix) for suffix in SQLITE_COMPANIONS]
    return paths


def scene_inputs(paths: Iterable[Path], search: bool = False) -> list[Path | tuple[Path, str]]:
    """What reading the scenes ``paths`` may open: each path, the sidecars beside a scene file
    (existing files named ``<stem>.*`` or ``<stem>_*``, and the folder's ``intrinsics.*`` /
    ``camera_info.*`` / ``camera.*``), every file of an Ensenso file-camera folder.

    search: folders that are not file cameras stand for the scenes :func:`store.read.find_scenes`
    finds in them (as ``binpick inspect DIR`` reads them); otherwise a folder is one input.
    """
    scenes: list[Path] = []
    for path in map(Path, paths):
        if search and path.is_dir() and not is_file_camera_folder(path):
            with contextlib.suppress(Exception):  # an unreadable folder is reported when read
                scenes += find_scenes(path)
        else:
            scenes.append(path)
    found: list[Path | tuple[Path, str]] = list(scenes)
    by_folder: dict[Path, dict[str, Path]] = {}
    for scene in scenes:
        read_with = f"a file read with the scene {scene}"
        if scene.is_dir():
            found += [(p, read_with) for p in _files_in(scene)]
        elif scene.suffix.lower() in SCENE_EXTENSIONS:
            by_folder.setdefault(scene.parent, {})[scene.stem] = scene
            found += [(p, read_with) for p in sidecar.candidates(scene) if p.exists()]
    for folder, stems in by_folder.items():
        for name in _names_in(folder):
            stem = _stem_of(name, stems)
            if stem is not None:
                found.append((folder / name, f"named after the scene {stems[stem]} (one of its files)"))
    return found


def _files_in(folder: Path) -> list[Path]:
    try:
        return [p for p in folder.iterdir() if not p.is_dir()]
    except OSError:
        return []


def _names_in(folder: Path) -> list[str]:
    try:
        return os.listdir(folder)
    except OSError:
        return []


def _stem_of(name: str, stems: dict[str, Path]) -> str | None:
    """The one of ``stems`` that ``name`` is ``<stem>.<...>`` or ``<stem>_<...>`` of, or None."""
    return next((name[:i] for i, ch in enumerate(name) if ch in "._" and name[:i] in stems), None)


def check_outputs(
    outputs: Sequence[Output | None],
    inputs: Iterable[Path | tuple[Path, str] | None] = (),
    databases: Iterable[Path | None] = (),
) -> None:
    """Refuse (:class:`OutputError`, one line) every output the module docstring lists.

    inputs: paths, or (path, what it is) as :func:`scene_inputs` gives them. ``None`` entries
    (flags not given) and ``-`` (standard input / output) are skipped. Reads nothing but the
    outputs' places and the first bytes of an existing output file."""
    given = [o for o in outputs if o is not None and str(o.path) != "-"]
    protected: list[tuple[Path, str]] = []
    for entry in inputs:
        path, what = entry if isinstance(entry, tuple) else (entry, "the input")
        if path is not None and str(path) != "-":
            protected.append((Path(path), what))
    for database in (Path(d) for d in databases if d is not None):
        protected.append((database, "the database"))
        protected += [(c, f"the database's {c.name[len(database.name) :]} file") for c in companions(database)]
    for index, output in enumerate(given):
        for written in output.written():
            for path, what in protected:
                if _same_file(written, path):
                    shown = what if path == written or what[:4] != "the " else f"{what} {path}"
                    raise OutputError(
                        f"{output.flag}: {output.path} is {shown}; binpick never writes over what it reads"
                    )
        owner = _database_owning(output.path)
        if owner is not None:
            raise OutputError(
                f"{output.flag}: {output.path} is the {output.path.name[len(owner.name) :]} file of the database {owner}"
                "; binpick never writes over a database"
            )
        for other in given[:index]:
            if any(_same_file(a, b) for a in output.written() for b in other.written()):
                raise OutputError(f"{output.flag}: {output.path} is also {other.flag}; give two different paths")
        _check_suffix(output)
        _check_place(output)
        _check_existing(output)


def _database_owning(path: Path) -> Path | None:
    """The existing SQLite database whose companion ``path`` is by its name (``X-wal`` ...), or None."""
    for suffix in SQLITE_COMPANIONS:
        if path.name.endswith(suffix) and len(path.name) > len(suffix):
            base = path.with_name(path.name[: -len(suffix)])
            try:
                if not stat.S_ISREG(os.stat(base).st_mode):  # never open a FIFO (it would block)
                    continue
                with open(base, "rb") as fh:
                    if fh.read(16) == SQLITE_MAGIC:
                        return base
            except OSError:
                pass
    return None


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file: the same real path (symbolic links followed) or the
    same inode (a hard link)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samestat(os.stat(a), os.stat(b))
    except OSError:
        return False


def _check_suffix(output: Output) -> None:
    suffixes = _SUFFIXES.get(output.kind)
    if suffixes and output.path.suffix.lower() not in suffixes and not output.path.is_dir():
        raise OutputError(
            f"{output.flag}: {output.path} must end in {' or '.join(suffixes)} (it is written as "
            f"{_KIND_NAMES[output.kind]})"
        )


def _check_place(output: Output) -> None:
    """The output's folder exists (or can be made) and the path can hold what is written."""
    path = output.path
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{output.flag}: cannot write {path}: {parent} is not a folder")
            break
        if not output.make_parents:
            raise NotFoundError(f"{output.flag}: folder {path.parent} does not exist")
    try:
        info = path.stat()
    except FileNotFoundError:
        return
    except OSError as error:
        raise OutputError(f"{output.flag}: cannot write {path} ({error.strerror or error})") from None
    if output.kind == "folder":
        if not stat.S_ISDIR(info.st_mode):
            raise OutputError(f"{output.flag}: {path} exists and is not a folder")
        return
    if stat.S_ISDIR(info.st_mode):
        raise OutputError(f"{output.flag}: cannot write {path}: is a folder; give a file name")
    if not stat.S_ISREG(info.st_mode):
        kind = "FIFO" if stat.S_ISFIFO(info.st_mode) else "socket" if stat.S_ISSOCK(info.st_mode) else "device"
        raise OutputError(f"{output.flag}: cannot write {path}: is a {kind}, not a regular file")


def _check_existing(output: Output) -> None:
    path = output.path
    if output.kind == "folder":
        if output.existing == "empty" and path.is_dir() and any(path.iterdir()):
            raise OutputError(f"{output.flag}: {path} exists and is not empty; choose a new folder")
        return
    if not path.exists():
        return
    try:
        with open(path, "rb") as fh:
            head = fh.read(_SNIFF_BYTES)
    except OSError as error:
        raise OutputError(f"{output.flag}: cannot read {path} to see what it is ({error.strerror or error})") from None
    if _is_kind(output.kind, head, path):
        return
    raise OutputError(
        f"{output.flag}: {path} exists and is {_describe(head, path)}; binpick writes "
        f"{_KIND_NAMES[output.kind]} there and never replaces a file of another kind (choose another path)"
    )


def _is_kind(kind: str, head: bytes, path: Path) -> bool:
    """Whether an existing file starting with ``head`` is of ``kind`` (an empty file is any text
    or database file: nothing is lost)."""
    if kind == "database":
        return head.startswith(SQLITE_MAGIC) or not head
    if kind == "png":
        return head.startswith(_PNG_MAGIC) and not _is_depth_png(head)
    if kind == "npz":
        return head.startswith(_ZIP_MAGIC) and _npy_members_only(path)
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if kind == "html":
        return not text or text[:15].lower().startswith((b"<!doctype html", b"<html"))
    if kind == "jsonl":
        return not text or _json_object_line(text)
    return False


def _is_depth_png(head: bytes) -> bool:
    """A 16-bit single-channel PNG: a depth image, i.e. a scene (IHDR bit depth and colour type)."""
    return len(head) >= 26 and head[24] == 16 and head[25] == 0


def _npy_members_only(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError):
        return False
    return bool(names) and all(name.endswith(".npy") for name in names)


def _json_object_line(text: bytes) -> bool:
    line = text.split(b"\n", 1)[0]
    try:
        return isinstance(json.loads(line), dict)
    except (ValueError, UnicodeDecodeError):
        return False


def _describe(head: bytes, path: Path) -> str:
    if head.startswith(SQLITE_MAGIC):
        return "a SQLite database"
    if head.startswith(_SCENE_MAGICS) or (head.startswith(_PNG_MAGIC) and _is_depth_png(head)):
        return "a scene file"
    if head.startswith(_ZIP_MAGIC):
        return "a zip archive" + (" (a scene?)" if path.suffix.lower() in SCENE_EXTENSIONS else "")
    if head.startswith(_PNG_MAGIC):
        return "a PNG image"
    return "another kind of file"


@contextlib.contextmanager
def made_folders(path: Path, flag: str = "--out") -> Iterator[None]:
    """Make ``path``'s missing parent folders; when the block fails, remove the ones made here again
    (deepest first; a folder someone else filled meanwhile stays)."""
    made: list[Path] = []
    try:
        for parent in reversed(Path(path).parents):
            if not parent.exists():
                try:
                    parent.mkdir()
                except OSError as error:
                    raise OutputError(f"{flag}: cannot create {parent} ({error.strerror or error})") from None
                made.append(parent)
        yield
    except BaseException:
        for folder in reversed(made):
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


@contextlib.contextmanager
def leave_no_database(database: Path) -> Iterator[None]:
    """Make ``database``'s missing parent folders; when the block fails, remove the database (and
    its companions) if it did not exist before, and the folders made here, so a refused command
    leaves nothing behind."""
    database = Path(database)
    existed = database.exists()
    with made_folders(database, "--db"):
        try:
            yield
        except BaseException:
            if not existed:
                for path in (database, *companions(database)):
                    with contextlib.suppress(FileNotFoundError):
                        path.unlink()
            raise
