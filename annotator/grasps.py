"""One scene's grasps as the workflow sees them: candidates, scores, approach details, physics.

The model sits behind the small :class:`Scorer` protocol, so the app works before (and without) a
trained CNN: :class:`SamplerQualityScorer` ranks by the sampler's own quality and approaches
straight along the camera axis (4-DoF).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from annotator.physics import PhysicsHints, hint_region_corners, physics_hints, swept_volume_mask
from model.approach import four_dof_poses, six_dof_poses
from model.crops import CropConfig, display_height, extract_crops
from model.gripper import Gripper
from model.guards import GuardReport, in_working_volume
from model.sampling import contact_friction_angles
from store.candidates import Candidates
from store.scene import Scene

#: how far (metres) outside the guards' working volume depth counts as stray (not drawn by default):
#: far enough that the bin's walls and rims around the heap stay in view
STRAY_MARGIN_M = 0.10


@dataclass(frozen=True)
class GraspDetails:
    """What the model says about K chosen candidates beyond the score.

    v: (K, 3) approach pose vector in the camera frame (grasp centre -> its tip, opposite to the
        approach, length L), NaN rows where the model gives none.
    crops: (K, S, S) float32 the crops the CNN saw, or None.
    peak_crop: (K, 2) crop pixels (u, v) of the predicted approach dot, NaN where none.
    image_to_crop: (K, 2, 3) affine from image pixels to crop pixels, or None.
    """

    v: np.ndarray
    crops: np.ndarray | None = None
    peak_crop: np.ndarray | None = None
    image_to_crop: np.ndarray | None = None

    def row(self, k: int) -> GraspDetails:
        """The details of the ``k``-th of the K candidates alone (K = 1)."""

        def one(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[k : k + 1]

        return GraspDetails(
            v=self.v[k : k + 1],
            crops=one(self.crops),
            peak_crop=one(self.peak_crop),
            image_to_crop=one(self.image_to_crop),
        )


class Scorer(Protocol):
    """Scores candidates and, for a few, predicts their approach."""

    @property
    def version(self) -> str | None:
        """Model version recorded with each label (None when no model is shown)."""
        ...

    def score(self, scene: Scene, candidates: Candidates) -> np.ndarray:
        """(N,) float32 in [0, 1]: probability that each grasp succeeds."""
        ...

    def details(self, scene: Scene, candidates: Candidates) -> GraspDetails:
        """Approach and crops for every candidate given (the caller passes only a few)."""
        ...


class SamplerQualityScorer:
    """The stand-in before a CNN exists: the sampler's quality as the score, 4-DoF approach.

    Crops are cut as a model would (metric, 1.5 x the gripper's largest opening) for the view.
    """

    version: str | None = None

    def __init__(self, gripper: Gripper) -> None:
        self.crop = CropConfig.for_gripper(gripper.opening_max_m)

    def score(self, scene: Scene, candidates: Candidates) -> np.ndarray:
        return np.clip(candidates.quality.astype(np.float32), 0.0, 1.0)

    def details(self, scene: Scene, candidates: Candidates) -> GraspDetails:
        crops = extract_crops(scene, candidates, self.crop)
        return GraspDetails(
            v=np.full((len(candidates), 3), np.nan),
            crops=display_height(crops.images),
            image_to_crop=crops.image_to_crop,
        )


class Sampler(Protocol):
    def __call__(self, scene: Scene) -> Candidates: ...


@runtime_checkable
class ReportingSampler(Protocol):
    """A sampler that also says which working volume its guards estimated (``annotator.factory.GuardedSampler``)."""

    def __call__(self, scene: Scene) -> Candidates: ...

    def sample_with_report(self, scene: Scene) -> tuple[Candidates, GuardReport]: ...


@dataclass(eq=False)
class SceneGrasps:
    """A scene with its candidates and what is known about them (in memory for the app).

    scores: (N,) float32 shown score; score_kind: ``"cnn"`` or ``"sampler"``.
    friction: (N, 2) radians, per-contact friction angles (physics hints, all candidates).
    guards: what the real-depth guards decided on the scene (its working volume), None when the
    sampler ran none.
    """

    scene: Scene
    candidates: Candidates
    scores: np.ndarray
    score_kind: str
    model_version: str | None
    friction: np.ndarray
    gripper: Gripper
    guards: GuardReport | None = None
    _points: np.ndarray | None = field(default=None, repr=False)
    _stray: dict[float, np.ndarray] = field(default_factory=dict, repr=False)
    _details: dict[int, GraspDetails] = field(default_factory=dict, repr=False)
    _hints: dict[tuple[int, bool], PhysicsHints] = field(default_factory=dict, repr=False)
    #: one lock per cached value being computed, so a key press waits for a prefetch of the same
    #: candidate instead of computing it a second time (see :mod:`annotator.prefetch`)
    _computing: dict[Hashable, threading.Lock] = field(default_factory=dict, repr=False)
    _computing_lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def scene_id(self) -> str:
        return self.scene.scene_id

    def __len__(self) -> int:
        return len(self.candidates)

    @property
    def point_map(self) -> np.ndarray:
        """(H, W, 3) float32 camera-frame points, NaN where invalid (cached)."""
        if self._points is None:
            self._points = self.scene.point_map()
        return self._points

    def stray_depth(self, margin_m: float = STRAY_MARGIN_M) -> np.ndarray:
        """(H, W) bool: valid pixels whose point lies more than ``margin_m`` (metres) outside the
        working volume the guards estimated (depth a metre behind the bin, specks in front of it);
        all False when no working volume is known. Cached per margin."""
        if margin_m not in self._stray:
            stray = np.zeros(self.scene.valid.shape, bool)
            if self.guards is not None and (self.guards.depth_range_m is not None or self.guards.support is not None):
                valid = self.scene.valid
                stray[valid] = ~in_working_volume(self.guards, self.point_map[valid], margin_m)
            self._stray[margin_m] = stray
        return self._stray[margin_m]

    def points_in_view_of(self, corners_m: np.ndarray) -> np.ndarray:
        """(M, 3) float32 valid points whose pixels lie in the image box covering ``corners_m``
        (K, 3) camera-frame points: a slice of the organised point map, so cheap."""
        uv = np.asarray(self.scene.camera.project(corners_m))
        c0, r0 = np.floor(np.nanmin(uv, axis=0)).astype(int)
        c1, r1 = np.ceil(np.nanmax(uv, axis=0)).astype(int) + 1
        r0, r1 = max(r0, 0), min(r1, self.scene.height)
        c0, c1 = max(c0, 0), min(c1, self.scene.width)
        if r0 >= r1 or c0 >= c1:
            return np.zeros((0, 3), np.float32)
        window = self.point_map[r0:r1, c0:c1].reshape(-1, 3)
        return window[np.isfinite(window[:, 2])]

    def swept_points(self, T_camera_gripper: np.ndarray, width_m: float) -> np.ndarray:
        """(M, 3) float32 camera-frame points inside the open fingers' swept volume along the
        approach of a gripper at ``T_camera_gripper`` (4, 4) opened for ``width_m``
        (:func:`annotator.physics.swept_volume_mask`): what the gripper hits on its way in."""
        near = self.points_in_view_of(hint_region_corners(T_camera_gripper, width_m, self.gripper))
        return near[swept_volume_mask(near, T_camera_gripper, width_m, self.gripper)]

    def rescored(self, scorer: Scorer) -> SceneGrasps:
        """The same scene and candidates scored by ``scorer`` (another model): new scores; the
        approaches, crops and physics hints follow it when next asked for; the point map and the
        friction angles (the scene's, not the model's) are kept."""
        return replace(
            self,
            scores=_scores(scorer, self.scene, self.candidates),
            score_kind=_score_kind(scorer),
            model_version=scorer.version,
            _details={},
            _hints={},
        )

    def index_of(self, candidate_id: int) -> int | None:
        hits = np.flatnonzero(self.candidates.ids == candidate_id)
        return int(hits[0]) if hits.size else None

    def _lock_for(self, cache: dict, key: Hashable) -> threading.Lock:
        with self._computing_lock:
            return self._computing.setdefault((id(cache), key), threading.Lock())

    def _once(self, cache: dict, key: Hashable, compute: Callable[[], object]):
        """``cache[key]``, computed by ``compute()`` the first time; thread-safe, computed once."""
        if key in cache:
            return cache[key]
        with self._lock_for(cache, key):
            if key not in cache:
                cache[key] = compute()
        return cache[key]

    def prepare(self, indices: Iterable[int], scorer: Scorer, six_dof: bool = True) -> None:
        """Compute the details of candidates ``indices`` not cached yet in one batch of the model
        (a batch of a few costs about what one does), then their hints (:mod:`annotator.prefetch`)."""
        wanted = [int(i) for i in dict.fromkeys(int(i) for i in indices)]
        missing = sorted(i for i in wanted if i not in self._details)
        locks = [self._lock_for(self._details, i) for i in missing]  # in index order: no deadlock
        for lock in locks:
            lock.acquire()
        try:
            todo = [i for i in missing if i not in self._details]
            if todo:
                batch = scorer.details(self.scene, self.candidates.subset(np.array(todo)))
                for row, i in enumerate(todo):
                    self._details[i] = batch.row(row)
        finally:
            for lock in reversed(locks):
                lock.release()
        for i in wanted:
            self.hints(i, scorer, six_dof)

    def detail(self, index: int, scorer: Scorer) -> GraspDetails:
        """The model's approach and crop for one candidate (computed once, then cached; thread-safe)."""
        return self._once(
            self._details, index, lambda: scorer.details(self.scene, self.candidates.subset(np.array([index])))
        )

    def pose(self, index: int, scorer: Scorer, six_dof: bool = True) -> np.ndarray:
        """(4, 4) ``T_camera_gripper`` of one candidate, from the predicted approach or 4-DoF."""
        c = self.candidates
        centre, closing = c.center_m[index : index + 1], c.closing_m[index : index + 1]
        if six_dof:
            return six_dof_poses(centre, closing, self.detail(index, scorer).v[:1])[0]
        return four_dof_poses(centre, closing)[0]

    def hints(self, index: int, scorer: Scorer, six_dof: bool = True) -> PhysicsHints:
        """Physics hints of one candidate at its 6-DoF (or 4-DoF) pose (cached; thread-safe)."""

        def compute() -> PhysicsHints:
            a = self.friction[index]
            T = self.pose(index, scorer, six_dof)
            width = float(self.candidates.width_m[index])
            return physics_hints(
                self.points_in_view_of(hint_region_corners(T, width, self.gripper)),
                T,
                width,
                (float(a[0]), float(a[1])),
                self.gripper,
            )

        return self._once(self._hints, (index, six_dof), compute)

    def is_prepared(self, index: int, six_dof: bool = True) -> bool:
        """True when candidate ``index``'s hints (and so its details) are computed already."""
        return (index, six_dof) in self._hints


def build_scene_grasps(
    scene: Scene, candidates: Candidates, scorer: Scorer, gripper: Gripper, guards: GuardReport | None = None
) -> SceneGrasps:
    """Score the candidates and compute their friction angles; ``guards``: the sampler's guard report."""
    return SceneGrasps(
        scene=scene,
        candidates=candidates,
        scores=_scores(scorer, scene, candidates),
        score_kind=_score_kind(scorer),
        model_version=scorer.version,
        friction=contact_friction_angles(scene, candidates),
        gripper=gripper,
        guards=guards,
    )


def _scores(scorer: Scorer, scene: Scene, candidates: Candidates) -> np.ndarray:
    """(N,) float32 scores of ``candidates`` by ``scorer``."""
    return np.asarray(scorer.score(scene, candidates), dtype=np.float32).reshape(len(candidates))


def _score_kind(scorer: Scorer) -> str:
    """``"sampler"`` for the sampler's quality (no model version), else ``"cnn"``."""
    return "sampler" if scorer.version is None else "cnn"
