"""Finding moved scene files again by their content hash (``binpick db relink DIR``)."""

from __future__ import annotations

from pathlib import Path

from store.db.records import RelinkResult, SceneRecord
from store.scene import sha256_file


def find_moved(missing: list[SceneRecord], directory: Path) -> list[RelinkResult]:
    """New locations under ``directory`` of the ``missing`` scenes, matched by content hash.

    A plain file is hashed only if its size equals a missing scene's recorded size, or (no size
    recorded) its suffix equals that scene's suffix. Scenes whose hash covers more than one file
    (a capture inside an archive, a folder) are found through ``store.read.find_scenes`` when
    that reader exists.
    """
    if not missing:
        return []
    by_hash = {s.content_hash: s for s in missing}
    sizes = {s.size_bytes for s in missing if s.size_bytes is not None}
    suffixes = {s.path.suffix.lower() for s in missing if s.size_bytes is None}
    found: dict[str, RelinkResult] = {}
    for path in sorted(p for p in directory.rglob("*") if p.is_file()):
        size = path.stat().st_size
        if size not in sizes and path.suffix.lower() not in suffixes:
            continue
        scene = by_hash.get(sha256_file(path))
        if scene is not None and scene.scene_id not in found:
            found[scene.scene_id] = RelinkResult(scene.scene_id, scene.path, path)
    remaining = [s for s in missing if s.scene_id not in found]
    if remaining:
        for result in _found_by_readers(remaining, directory):
            found.setdefault(result.scene_id, result)
    return list(found.values())


def _found_by_readers(missing: list[SceneRecord], directory: Path) -> list[RelinkResult]:
    """Match through the scene readers' own content hashes (multi-capture archives, folders)."""
    try:
        from store.read import find_scenes  # type: ignore[attr-defined]
    except ImportError:
        return []
    by_id = {s.scene_id: s for s in missing}
    results = []
    try:
        listed = list(find_scenes(directory))
    except Exception:  # a reader failing on some unrelated file must not stop relinking
        return []
    for item in listed:
        source = getattr(item, "source", item)
        content_hash = getattr(source, "content_hash", None)
        capture = getattr(source, "capture", None)
        path = getattr(source, "path", None)
        if content_hash is None or path is None:
            continue
        scene_id = f"{content_hash[:16]}:{capture}" if capture else content_hash[:16]
        if scene_id in by_id:
            results.append(RelinkResult(scene_id, by_id[scene_id].path, Path(path)))
    return results
