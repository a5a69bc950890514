"""Reading scenes: one entry point for every format a user has on disk.

- :func:`read_scenes` (every capture of a source), :func:`read_scene` (the only or first, or the
  one ``options.capture`` names), :func:`find_scenes` (every scene under a folder, recursively).
- Formats, by path: an Ensenso file camera (``.zip``, ``.enscam`` or a folder holding
  ``<base>_left.png``, ``<base>_right.png`` and ``<base>_calib.json``); ``.tif``/``.tiff``
  (point map, telecentric render or float depth, see :mod:`store.readers.tiff`); ``.png`` (16-bit
  depth with a sidecar, see :mod:`store.readers.png`); ``.pcd``; ``.ply``.

Every error a file can cause is a :class:`SceneFormatError` whose message names the file.
"""

from __future__ import annotations

import dataclasses
import zipfile
from collections.abc import Callable
from pathlib import Path

from store.errors import SceneFormatError, SceneNotFoundError
from store.readers import common, ensenso, pcd, ply, png, tiff
from store.readers.options import ReadOptions
from store.scene import Scene

__all__ = ["SCENE_EXTENSIONS", "ReadOptions", "find_scenes", "read_scene", "read_scenes"]

Reader = Callable[[Path, ReadOptions], list[Scene]]

_READERS: dict[str, Reader] = {
    ".zip": ensenso.read,
    ".enscam": ensenso.read,
    ".tif": tiff.read,
    ".tiff": tiff.read,
    ".png": png.read,
    ".pcd": pcd.read,
    ".ply": ply.read,
}
#: file extensions that can be scenes (a folder can be one too: an Ensenso file camera)
SCENE_EXTENSIONS = tuple(_READERS)


def read_scenes(path: Path | str, options: ReadOptions | None = None) -> list[Scene]:
    """All scenes (captures) in ``path``; ``options.capture`` keeps only the one it names."""
    path = Path(path)
    options = options or ReadOptions()
    if path.is_dir():
        if not ensenso.is_file_camera_folder(path):
            raise SceneFormatError(
                f"{path}: folder is not an Ensenso file camera (no <base>_left.png, _right.png and "
                "_calib.json); pass the scene files inside it, or a command that searches folders (binpick inspect DIR)"
            )
        return ensenso.read(path, options)
    if not path.exists():
        raise SceneNotFoundError(f"{path}: no such file or folder")
    reader = _READERS.get(path.suffix.lower())
    if reader is not None:
        common.check_regular_file(path)
    if reader is None:
        known = ", ".join(SCENE_EXTENSIONS)
        raise SceneFormatError(
            f"{path}: unknown scene extension {path.suffix or '(none)'!r} (known: {known}, or a folder)"
        )
    return reader(path, options)


def read_scene(path: Path | str, options: ReadOptions | None = None) -> Scene:
    """The only, or first (in capture-name order), scene in ``path``, or the one ``options.capture`` names."""
    options = options or ReadOptions()
    if options.capture is None:
        options = dataclasses.replace(options, capture=0)
    return read_scenes(path, options)[0]


def capture_names(path: Path | str) -> list[str]:
    """The capture names of an Ensenso file camera with several captures (cheap: names only,
    nothing is reconstructed); ``[]`` for any other source (one scene, or unreadable: reported
    when read)."""
    path = Path(path)
    if path.is_dir() and not ensenso.is_file_camera_folder(path):
        return []
    if not path.is_dir() and path.suffix.lower() not in (".zip", ".enscam"):
        return []
    try:
        names = ensenso.capture_names(path)
    except SceneFormatError:
        return []
    return names if len(names) > 1 else []


def find_scenes(directory: Path | str) -> list[Path]:
    """Every scene under ``directory``, recursively, in sorted path order.

    An Ensenso file-camera folder is one scene (not searched further), as is a ``.zip``/
    ``.enscam`` holding one. Not scenes: sidecars (``.json``, ``.yaml``, ``.npz``, ground truth
    ``*.gt.*`` / ``*_gt.*``), 8-bit PNGs (images such as ``<stem>_left.png``), hidden files, and
    zip archives that are not file cameras.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise SceneFormatError(f"{directory}: not a folder")
    return _find_scenes(directory, set())


def _find_scenes(directory: Path, seen: set[Path]) -> list[Path]:
    """:func:`find_scenes` below ``directory``; ``seen`` holds the real folders searched (symlink loops)."""
    real = directory.resolve()
    if real in seen:
        return []
    seen.add(real)
    if ensenso.is_file_camera_folder(directory):
        return [directory]
    found: list[Path] = []
    try:
        entries = sorted(directory.iterdir())
    except OSError as error:
        raise SceneFormatError(f"{directory}: cannot list the folder ({error.strerror or error})") from None
    for entry in entries:
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            found += _find_scenes(entry, seen)
        elif _is_scene_file(entry):
            found.append(entry)
    return found


def _is_ground_truth(path: Path) -> bool:
    name = path.name.lower()
    stem = name.split(".", 1)[0]
    return ".gt." in name or stem.endswith("_gt") or "_gt_" in stem


def _is_scene_file(path: Path) -> bool:
    suffix = path.suffix.lower()
    if suffix not in _READERS or _is_ground_truth(path):
        return False
    if not common.is_regular_file(path):
        return True  # a FIFO or device named like a scene: refused when read, never opened here
    if suffix == ".png":
        return png.is_depth_png(path)
    if suffix in (".zip", ".enscam"):
        try:
            with zipfile.ZipFile(path) as archive:
                return bool(ensenso.captures_in(archive.namelist()))
        except (zipfile.BadZipFile, OSError, EOFError, ValueError):
            return True  # reported as corrupt when read, not silently skipped
    return True
