"""Importing a robot's pick log (:mod:`store.picklog`) into the database.

Every line is checked, its scene found (a file relative to the log, or a content hash of a
scene in the database) and its grasp resolved before anything is written: a candidate id must
be a candidate of its scene; a logged pose (``T_camera_gripper``, or ``T_world_gripper``
through the scene's ``T_world_camera``) is matched to the nearest candidate within the
tolerances of :class:`annotator.pick_match.MatchConfig`, else a candidate of source ``pick``
is made for it. A scene not yet in the database is read and sampled with the reader and
sampler ``binpick serve`` uses (:mod:`annotator.factory`), so the app shows the same
candidate ids. Then one transaction stores the scenes, candidates, attempts and the robot's
label events (:meth:`store.db.LabelStore.import_picks`).

By default one bad line refuses the whole log (:class:`PickImportError` names every bad line);
with ``skip_bad`` the good lines are imported and the bad ones returned.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from annotator.pick_match import MatchConfig, candidates_from_poses, match_poses
from model.gripper import Gripper
from store.candidates import Candidates, hex_to_id
from store.db import LabelStore, NewPick, NotFoundError
from store.db.connection import utc_now
from store.errors import BinpickError
from store.picklog import PickLogError, PickRecord, check_lines, robot_label
from store.scene import Scene

#: threads reading and sampling the log's scenes
WORKERS = min(4, os.cpu_count() or 1)

SceneReader = Callable[..., Scene]
Sampler = Callable[[Scene], Candidates]


class PickImportError(BinpickError):
    """A pick log with bad lines, refused whole: ``errors`` holds one :class:`PickLogError` per line."""

    def __init__(self, name: str, errors: list[PickLogError]) -> None:
        self.errors = errors
        lines = "\n".join(f"  {e}" for e in errors)
        super().__init__(
            f"{name}: {len(errors)} bad line(s), nothing imported (--skip-bad imports the good ones):\n{lines}"
        )


@dataclass(frozen=True)
class PickImport:
    """What an import did. imported: attempts added; matched: of those, attempts on a stored or
    sampled candidate (named or matched by pose); created: candidates made from logged poses;
    duplicates: lines stored already (a re-import); skipped: the bad lines (``skip_bad``);
    scenes_added: scenes read and registered now."""

    log: str
    imported: int
    matched: int
    created: int
    duplicates: int
    skipped: list[PickLogError] = field(default_factory=list)
    scenes_added: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "imported": self.imported,
            "matched": self.matched,
            "created": self.created,
            "skipped": [{"line": e.line, "error": str(e)} for e in self.skipped],
            "duplicates": self.duplicates,
            "scenes_added": self.scenes_added,
        }


@dataclass
class _SceneWork:
    """One scene of the log: the scene, the candidates poses are matched against, whether it is new."""

    scene: Scene
    candidates: Candidates
    new: bool


def import_key(scene_id: str, record: PickRecord) -> str:
    """The key that makes a re-import add nothing: scene, time, approach, attempt and cycle when
    the line has a time; else the whole line's content (with the scene as its id)."""
    if record.time is not None:
        basis: Any = [scene_id, record.time, record.approach, record.attempt, record.cycle]
    else:
        basis = [scene_id, {k: v for k, v in record.to_json().items() if k != "scene"}]
    return hashlib.sha256(json.dumps(basis, sort_keys=True, ensure_ascii=False).encode()).hexdigest()


def _read_log(path: Path) -> list[bytes]:
    try:
        return path.read_bytes().splitlines()
    except FileNotFoundError:
        raise NotFoundError(f"{path}: no such pick log") from None
    except OSError as error:
        raise BinpickError(f"{path}: cannot read the pick log ({error.strerror})") from None


class PickLogImporter:
    """Imports pick logs into ``store``, reading and sampling new scenes as ``binpick serve`` does."""

    def __init__(
        self, store: LabelStore, reader: SceneReader, sampler: Sampler, gripper: Gripper, match: MatchConfig
    ) -> None:
        self.store, self.reader, self.sampler, self.gripper, self.match = store, reader, sampler, gripper, match

    def run(self, log: Path | str, skip_bad: bool = False) -> PickImport:
        """Import ``log``; raises :class:`PickImportError` for bad lines unless ``skip_bad``."""
        log = Path(log)
        name = str(log)
        good, bad = check_lines(_read_log(log), name)
        first: dict[str, PickRecord] = {}
        for _, record in good:
            first.setdefault(self._scene_key(record, log), record)
        # scenes are read and sampled in parallel (OpenCV and numpy release the GIL)
        with ThreadPoolExecutor(max_workers=min(WORKERS, max(len(first), 1))) as pool:
            resolved = pool.map(lambda r: self._resolve_scene(r, log), first.values())
            scenes: dict[str, _SceneWork | str] = dict(zip(first, resolved, strict=True))
        by_scene: dict[str, list[tuple[int, PickRecord]]] = {}
        for number, record in good:
            key = self._scene_key(record, log)
            work = scenes[key]
            if isinstance(work, str):
                bad.append(PickLogError(name, number, "scene", work))
            else:
                by_scene.setdefault(key, []).append((number, record))
        picks: list[tuple[int, NewPick]] = []
        made: list[Candidates] = []
        for key, lines in by_scene.items():
            work = scenes[key]
            assert isinstance(work, _SceneWork)
            resolved, created, errors = self._resolve_grasps(work, lines, name, str(log))
            picks += resolved
            bad += errors
            if len(created):
                made.append(created)
        bad.sort(key=lambda e: e.line)
        if bad and not skip_bad:
            raise PickImportError(name, bad)
        picks.sort(key=lambda p: p[0])
        works = [w for w in scenes.values() if isinstance(w, _SceneWork) and w.new]
        used = {p.scene_id for _, p in picks}
        works = [w for w in works if w.scene.scene_id in used]
        imported, duplicates, matched = self.store.import_picks(
            [w.scene for w in works], [w.candidates for w in works], made, [p for _, p in picks]
        )
        return PickImport(name, imported, matched, sum(len(c) for c in made), duplicates, bad, len(works))

    @staticmethod
    def _scene_key(record: PickRecord, log: Path) -> str:
        path = record.scene_path(log)
        return record.scene if path is None else str(path.absolute())

    def _resolve_scene(self, record: PickRecord, log: Path) -> _SceneWork | str:
        """The scene of a line, read (and sampled when new); a string says why it cannot be."""
        path = record.scene_path(log)
        capture = None
        if path is None:  # a content hash: a scene the database knows
            digest = record.scene.split(":", 1)[1]
            known = [s for s in self.store.scenes() if s.content_hash == digest]
            if not known:
                return f"no scene with content hash {digest[:16]}... in {self.store.path} (give its path)"
            path, capture = known[0].path, known[0].capture
        if not path.exists():
            return f"{path}: no such scene file"
        try:
            scene = self.reader(path) if capture is None else self.reader(path, capture)
        except BinpickError as error:
            return str(error)
        try:
            stored = self.store.candidates_for_scene(scene.scene_id)
        except NotFoundError:
            stored = None
        if stored is not None and len(stored):
            return _SceneWork(scene, stored, new=False)
        return _SceneWork(scene, self.sampler(scene), new=True)

    def _resolve_grasps(
        self, work: _SceneWork, lines: list[tuple[int, PickRecord]], name: str, log: str
    ) -> tuple[list[tuple[int, NewPick]], Candidates, list[PickLogError]]:
        """Each line's executed candidate: named, matched by pose, or made (vectorised per scene)."""
        scene, cands = work.scene, work.candidates
        ids = cands.ids
        order = np.argsort(ids)
        errors: list[PickLogError] = []
        out: list[tuple[int, NewPick]] = []
        named = [(n, r) for n, r in lines if r.candidate_id is not None]
        posed = [(n, r) for n, r in lines if r.candidate_id is None]
        if named:
            wanted = np.array([hex_to_id(r.candidate_id or "") for _, r in named], dtype=np.int64)
            at = np.clip(np.searchsorted(ids[order], wanted), 0, max(len(ids) - 1, 0))
            hit = (ids[order][at] == wanted) if len(ids) else np.zeros(len(wanted), bool)
            for (number, record), cid, ok in zip(named, wanted.tolist(), hit.tolist(), strict=True):
                if not ok:
                    errors.append(
                        PickLogError(
                            name, number, "candidate_id",
                            f"{record.candidate_id} is not a candidate of scene {scene.scene_id} (as sampled with this gripper)",
                        )
                    )  # fmt: skip
                    continue
                out.append((number, self._new_pick(scene, record, cid, None, True, log, number)))
        created = Candidates.empty(scene.scene_id)
        if posed:
            T = np.stack([self._camera_pose(scene, r) for _, r in posed])
            widths = np.array([r.width_m for _, r in posed], dtype=np.float64)
            m = match_poses(cands, T, self.match)
            lost = np.flatnonzero(m.index < 0)
            cid = np.where(m.index >= 0, ids[np.maximum(m.index, 0)] if len(ids) else 0, 0).astype(np.int64)
            if len(lost):
                fresh = candidates_from_poses(scene, T[lost], widths[lost], self.gripper)
                cid[lost] = fresh.ids
                known = np.isin(fresh.ids, ids)  # the same grasp stored before under a wider pose difference
                _, first = np.unique(fresh.ids, return_index=True)
                keep = np.zeros(len(fresh), bool)
                keep[first] = True
                created = fresh.subset(np.flatnonzero(keep & ~known))
            for j, (number, record) in enumerate(posed):
                pose = T[j].reshape(-1).tolist()
                out.append(
                    (number, self._new_pick(scene, record, int(cid[j]), pose, bool(m.index[j] >= 0), log, number))
                )
        return out, created, errors

    @staticmethod
    def _camera_pose(scene: Scene, record: PickRecord) -> np.ndarray:
        """(4, 4) T_camera_gripper of a line with a pose (the robot's base frame converted)."""
        if record.T_camera_gripper is not None:
            return record.T_camera_gripper
        assert record.T_world_gripper is not None
        return np.linalg.inv(scene.T_world_camera) @ record.T_world_gripper

    @staticmethod
    def _new_pick(
        scene: Scene,
        record: PickRecord,
        candidate_id: int,
        pose: list[float] | None,
        matched: bool,
        log: str,
        line: int,
    ) -> NewPick:
        success = record.outcome == "success"
        return NewPick(
            key=import_key(scene.scene_id, record),
            scene_id=scene.scene_id,
            candidate_id=candidate_id,
            success=success,
            failure_cause=record.failure_cause,
            created_at=record.time or utc_now(),
            model_version=record.model_version,
            approach=record.approach,
            T_camera_gripper=pose,
            width_m=record.width_m,
            width_at_close_m=record.width_at_close_m,
            attempt=None if record.attempt is None else str(record.attempt),
            cycle=None if record.cycle is None else str(record.cycle),
            matched=matched,
            record=json.dumps(record.to_json(), ensure_ascii=False, allow_nan=False),
            log_path=log,
            log_line=line,
            robot_label=robot_label(success, record.failure_cause),
        )


__all__ = ["PickImport", "PickImportError", "PickLogImporter", "import_key"]
