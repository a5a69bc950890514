"""Importing a robot's pick log (:mod:`store.picklog`) into the database, streamed.

The log is read twice, line by line, never whole (:func:`store.picklog.read_lines`: a regular file
within the stated bounds). The first pass checks every line and collects the log's scenes (a
file relative to the log, or a content hash of a scene in the database); each scene is then read
and sampled once (only its id, camera, pose and candidates are kept, not its pixels). The second
pass, inside one transaction (:meth:`store.db.LabelStore.import_picks`), resolves the lines'
grasps batch by batch (:data:`BATCH_LINES` lines at a time, vectorised per scene) and writes
them: a candidate id must be a candidate of its scene; a logged pose (``T_camera_gripper``, or
``T_world_gripper`` through the scene's ``T_world_camera``) is matched to the nearest candidate
within the tolerances of :class:`annotator.pick_match.MatchConfig`, else a candidate of source
``pick`` is made for it. A scene not yet in the database is read and sampled with the reader and
sampler ``binpick serve`` uses (:mod:`annotator.factory`), so the app shows the same candidate
ids. What the import holds across the log is per scene (its candidates), never per line; a
re-imported line is found by the database's unique import key.

By default one bad line refuses the whole log (:class:`PickImportError` names every bad line;
the transaction is rolled back, nothing is written); with ``skip_bad`` the good lines are
imported and the bad ones returned. A log changed between the two passes is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from annotator.pick_match import MatchConfig, candidates_from_poses, match_poses
from model.gripper import Gripper
from store.camera import Camera
from store.candidates import Candidates, hex_to_id
from store.db import LabelStore, NewPick, NotFoundError, PickBatch
from store.db.connection import utc_now
from store.db.scenes import scene_row
from store.errors import BinpickError
from store.picklog import (
    PickLogError,
    PickLogRefused,
    PickRecord,
    open_pick_log,
    parse_line,
    read_lines,
    robot_label,
)
from store.scene import Scene

#: threads reading and sampling the log's scenes
WORKERS = min(4, os.cpu_count() or 1)
#: lines resolved and written together in the second pass (a line holds at most
#: :data:`store.picklog.MAX_LINE_BYTES`; a batch's poses are matched against a scene's candidates at once)
BATCH_LINES = 512

SceneReader = Callable[..., Scene]
Sampler = Callable[[Scene], Candidates]


class PickImportError(BinpickError):
    """A pick log with bad lines, refused whole: ``errors`` holds one :class:`PickLogError` per line."""

    def __init__(self, name: str, errors: list[PickLogError]) -> None:
        self.errors = errors
        if len(errors) == 1:  # one line
            super().__init__(f"{errors[0]} (nothing imported; --skip-bad imports the good lines)")
            return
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
    """One scene of the log without its pixels: ``scene_id``, ``camera`` and ``T_world_camera``
    (what resolving a grasp needs), ``row`` (its ``scenes`` row, for a new one), the
    ``candidates`` poses are matched against, whether it is ``new``; during the second pass
    whether it was ``written`` and the ids of the candidates ``made`` from its poses."""

    scene_id: str
    camera: Camera
    T_world_camera: np.ndarray
    row: tuple
    candidates: Candidates
    new: bool
    written: bool = False
    made: set[int] = field(default_factory=set)

    @classmethod
    def of(cls, scene: Scene, candidates: Candidates, new: bool) -> _SceneWork:
        return cls(scene.scene_id, scene.camera, scene.T_world_camera, scene_row(scene), candidates, new)


@dataclass
class _Scan:
    """What the first pass keeps: the first line of each scene (by :meth:`PickLogImporter._scene_key`),
    the bad lines, and the bytes read with their sha256 (the second pass reads the same)."""

    first: dict[str, PickRecord] = field(default_factory=dict)
    bad: list[PickLogError] = field(default_factory=list)
    end: int = 0
    digest: str = ""


@dataclass
class _Tally:
    """Counts of the second pass besides the database's: candidates made, scenes added."""

    created: int = 0
    scenes_added: int = 0


def import_key(scene_id: str, record: PickRecord) -> str:
    """The key that makes a re-import add nothing: scene, time, approach, attempt and cycle when
    the line has a time; else the whole line's content (with the scene as its id)."""
    if record.time is not None:
        basis: Any = [scene_id, record.time, record.approach, record.attempt, record.cycle]
    else:
        basis = [scene_id, {k: v for k, v in record.to_json().items() if k != "scene"}]
    return hashlib.sha256(json.dumps(basis, sort_keys=True, ensure_ascii=False).encode()).hexdigest()


class PickLogImporter:
    """Imports pick logs into ``store``, reading and sampling new scenes as ``binpick serve`` does."""

    def __init__(
        self, store: LabelStore, reader: SceneReader, sampler: Sampler, gripper: Gripper, match: MatchConfig
    ) -> None:
        self.store, self.reader, self.sampler, self.gripper, self.match = store, reader, sampler, gripper, match
        self._keys: dict[tuple[str, Path], str] = {}

    def run(self, log: Path | str, skip_bad: bool = False) -> PickImport:
        """Import ``log``; raises :class:`PickImportError` for bad lines unless ``skip_bad``
        (module docstring: two streamed passes, one transaction)."""
        log = Path(log)
        name = str(log)
        with open_pick_log(log) as fh:
            scan = self._scan(fh, log)
            # scenes are read and sampled in parallel (OpenCV and numpy release the GIL)
            with ThreadPoolExecutor(max_workers=min(WORKERS, max(len(scan.first), 1))) as pool:
                resolved = pool.map(lambda r: self._resolve_scene(r, log), scan.first.values())
                scenes: dict[str, _SceneWork | str] = dict(zip(scan.first, resolved, strict=True))
            second = _SecondPass(self, fh, log, scan, scenes, refuse=not skip_bad)
            if scan.bad and not skip_bad:  # refused already: the second pass, without the database,
                for _ in second():  # only names the other bad lines, and ends in PickImportError
                    pass
            imported, duplicates, matched = self.store.import_picks(second)
        tally = second.tally
        return PickImport(name, imported, matched, tally.created, duplicates, second.bad, tally.scenes_added)

    def _scan(self, fh: IO[bytes], log: Path) -> _Scan:
        """The first pass: every line checked, the first line of each scene kept, nothing else."""
        scan, name, digest = _Scan(), str(log), hashlib.sha256()
        for number, line in enumerate(read_lines(fh, name, digest=digest), start=1):
            try:
                record = parse_line(line, number, name)
            except PickLogError as error:
                scan.bad.append(error)
                continue
            if record is not None:
                scan.first.setdefault(self.scene_key(record, log), record)
        scan.end, scan.digest = fh.tell(), digest.hexdigest()
        return scan

    def batch(
        self,
        lines: list[tuple[int, str, PickRecord]],
        scenes: dict[str, _SceneWork | str],
        log: Path,
        bad: list[PickLogError],
        tally: _Tally,
    ) -> PickBatch:
        """Good lines (number, scene key, record) of known scenes resolved, grouped by scene: what to write for them (the
        scenes and sampled candidates of new scenes on their first good line, candidates made from
        poses once per import)."""
        by_scene: dict[str, list[tuple[int, PickRecord]]] = {}
        for number, key, record in lines:
            by_scene.setdefault(key, []).append((number, record))
        rows, sampled, made = [], [], []
        picks: list[tuple[int, NewPick]] = []
        for key, group in by_scene.items():
            work = scenes[key]
            assert isinstance(work, _SceneWork)
            resolved, created, errors = self._resolve_grasps(work, group, str(log), str(log))
            bad.extend(errors)
            if resolved and work.new and not work.written:
                rows.append(work.row)
                sampled.append(work.candidates)
                tally.scenes_added += 1
            work.written = work.written or bool(resolved)
            fresh = np.flatnonzero(~np.isin(created.ids, np.fromiter(work.made, np.int64, len(work.made))))
            if len(fresh):
                made.append(created.subset(fresh))
                work.made.update(created.ids[fresh].tolist())
                tally.created += len(fresh)
            picks += resolved
        picks.sort(key=lambda p: p[0])
        return PickBatch(rows, sampled, made, [p for _, p in picks])

    def scene_key(self, record: PickRecord, log: Path) -> str:
        """The scene a line names: its content hash, or its file's absolute path (remembered per
        ``scene`` text: one entry per scene of the log)."""
        key = self._keys.get((record.scene, log))
        if key is None:
            path = record.scene_path(log)
            key = self._keys[record.scene, log] = record.scene if path is None else str(path.absolute())
        return key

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
            return _SceneWork.of(scene, stored, new=False)
        return _SceneWork.of(scene, self.sampler(scene), new=True)

    def _resolve_grasps(
        self, work: _SceneWork, lines: list[tuple[int, PickRecord]], name: str, log: str
    ) -> tuple[list[tuple[int, NewPick]], Candidates, list[PickLogError]]:
        """Each line's executed candidate: named, matched by pose, or made (vectorised per scene)."""
        scene, cands = work, work.candidates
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
    def _camera_pose(scene: _SceneWork, record: PickRecord) -> np.ndarray:
        """(4, 4) T_camera_gripper of a line with a pose (the robot's base frame converted)."""
        if record.T_camera_gripper is not None:
            return record.T_camera_gripper
        assert record.T_world_gripper is not None
        return np.linalg.inv(scene.T_world_camera) @ record.T_world_gripper

    @staticmethod
    def _new_pick(
        scene: _SceneWork,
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


class _SecondPass:
    """The second pass over a log (:meth:`PickLogImporter.run`), as the batches
    :meth:`store.db.LabelStore.import_picks` writes; each call starts it afresh (a retried
    transaction). ``bad``: every bad line, by line number; ``tally``: what it made."""

    def __init__(
        self,
        importer: PickLogImporter,
        fh: IO[bytes],
        log: Path,
        scan: _Scan,
        scenes: dict[str, _SceneWork | str],
        refuse: bool,
    ) -> None:
        self.importer, self.fh, self.log, self.scan, self.scenes, self.refuse = importer, fh, log, scan, scenes, refuse
        self.bad: list[PickLogError] = []
        self.tally = _Tally()

    def __call__(self) -> Iterator[PickBatch]:
        """The same bytes as the first pass again, :data:`BATCH_LINES` good lines at a time resolved
        into a :class:`store.db.PickBatch`; ends in :class:`PickImportError` when ``refuse`` and a
        line is bad (the caller's transaction rolls back), in :class:`store.picklog.PickLogRefused`
        when the log changed between the passes."""
        name, importer = str(self.log), self.importer
        self.bad, self.tally = list(self.scan.bad), _Tally()
        for work in self.scenes.values():
            if isinstance(work, _SceneWork):
                work.written, work.made = False, set()
        self.fh.seek(0)
        digest = hashlib.sha256()
        pending: list[tuple[int, str, PickRecord]] = []
        for number, line in enumerate(read_lines(self.fh, name, end=self.scan.end, digest=digest), start=1):
            try:
                record = parse_line(line, number, name)
            except PickLogError:
                continue  # named by the first pass
            if record is None:
                continue
            key = importer.scene_key(record, self.log)
            work = self.scenes.get(key)
            if work is None:
                raise PickLogRefused(f"{name}: changed while it was imported (a new scene on line {number}); retry")
            if isinstance(work, str):
                self.bad.append(PickLogError(name, number, "scene", work))
                continue
            pending.append((number, key, record))
            if len(pending) >= BATCH_LINES:
                yield importer.batch(pending, self.scenes, self.log, self.bad, self.tally)
                pending = []
        if pending:
            yield importer.batch(pending, self.scenes, self.log, self.bad, self.tally)
        if digest.hexdigest() != self.scan.digest:
            raise PickLogRefused(f"{name}: changed while it was imported; retry")
        self.bad.sort(key=lambda e: e.line)
        if self.bad and self.refuse:
            raise PickImportError(name, self.bad)


__all__ = ["PickImport", "PickImportError", "PickLogImporter", "import_key"]
