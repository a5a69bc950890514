"""Finding moved scene files again by their content hash (``binpick db relink DIR``).

A scene's content hash is what its reader hashed (for an Ensenso file camera: the left image,
right image and camera JSON of the capture; for other formats: the file and its sidecar), so
matching tries, cheapest first:

1. plain files whose bytes hash to a missing scene's hash (only files of the recorded size, or,
   where no size is recorded, of the same suffix);
2. Ensenso file cameras (``.zip``, ``.enscam``, folders) found by ``store.read.find_scenes``:
   their captures' members are hashed as the reader hashes them, without reconstruction;
3. other scene files with a missing scene's suffix: read with ``store.read.read_scenes``.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

from store.db.records import RelinkResult, SceneRecord
from store.errors import BinpickError
from store.read import find_scenes, read_scenes
from store.readers.common import sha256_bytes
from store.readers.ensenso import FORMAT, captures_in
from store.scene import SceneSource, sha256_file

ENSENSO_FORMAT = "ensenso-filecamera"


def find_moved(missing: list[SceneRecord], directory: Path) -> list[RelinkResult]:
    """New locations under ``directory`` of the ``missing`` scenes (at most one each)."""
    directory = directory.resolve()  # recorded paths are absolute, whatever the working folder
    found: dict[str, RelinkResult] = {}

    def take(scene_id: str, path: Path) -> None:
        scene = by_id.get(scene_id)
        if scene is not None and scene_id not in found:
            found[scene_id] = RelinkResult(scene_id, scene.path, path)

    by_id = {s.scene_id: s for s in missing}
    by_hash = {s.content_hash: s.scene_id for s in missing if s.capture is None}
    sizes = {s.size_bytes for s in missing if s.size_bytes is not None}
    suffixes = {s.path.suffix.lower() for s in missing if s.size_bytes is None}
    for path in sorted(p for p in directory.rglob("*") if p.is_file() and not p.name.startswith(".")):
        if path.stat().st_size in sizes or path.suffix.lower() in suffixes:
            if (scene_id := by_hash.get(sha256_file(path))) is not None:
                take(scene_id, path)
    if len(found) == len(missing):
        return list(found.values())
    remaining = [s for s in missing if s.scene_id not in found]
    want_ensenso = any(s.format == ENSENSO_FORMAT for s in remaining)
    other_suffixes = {s.path.suffix.lower() for s in remaining if s.format != ENSENSO_FORMAT}
    for path in find_scenes(directory):
        if len(found) == len(missing):
            break
        is_camera = path.is_dir() or path.suffix.lower() in (".zip", ".enscam")
        if want_ensenso and is_camera:
            for scene_id in ensenso_scene_ids(path):
                take(scene_id, path)
        elif path.suffix.lower() in other_suffixes:
            try:
                scenes = read_scenes(path)
            except BinpickError:  # an unrelated broken file must not stop relinking
                continue
            for scene in scenes:
                take(scene.scene_id, path)
    return list(found.values())


def ensenso_scene_ids(path: Path) -> list[str]:
    """``Scene.scene_id`` of every capture of an Ensenso file camera, from its members' bytes.

    Hashes left image, right image and camera JSON as ``store.readers.ensenso`` does (checked
    against the reader by a test on a real capture); [] for anything unreadable.
    """
    try:
        if path.is_dir():
            names = [p.name for p in path.iterdir() if p.is_file()]
            captures = captures_in(names)
            blobs = [[(path / n).read_bytes() for n in (c.left, c.right, c.calib)] for c in captures]
        else:
            with zipfile.ZipFile(path) as archive:
                captures = captures_in(i.filename for i in archive.infolist() if not i.is_dir())
                blobs = [[archive.read(n) for n in (c.left, c.right, c.calib)] for c in captures]
    except (OSError, zipfile.BadZipFile, zlib.error, EOFError, ValueError, NotImplementedError):
        return []
    multi = len(captures) > 1
    return [
        SceneSource(path, FORMAT, sha256_bytes(*parts), capture.base if multi else None).scene_id
        for capture, parts in zip(captures, blobs, strict=True)
    ]
