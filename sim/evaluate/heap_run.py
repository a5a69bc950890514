"""The paper's experiment in simulation: emptying held-out heaps, 6-DoF against 4-DoF, paired.

Each held-out heap (seeds from 900001, never used for training) is made like the training heaps
(:func:`sim.synth.make_scene`) and then emptied, one pick at a time:

1. **A heap state** is the heap as it lies, captured with the Ensenso-like camera. Candidates are
   sampled on the noisy depth inside the bin (:func:`sim.dataset.bin_roi`) and scored by the CNN.
2. **An attempt**: the model's best candidate not yet excluded from this state, with its
   predicted approach (the pose decoder), is judged against the ground truth
   (:meth:`sim.labels.SceneLabeller.judge`: contacts on one part inside the friction cone, not
   mostly occluded, the part's weight held against gravity's torque, the gripper free of
   collisions along its approach): the ``six_dof`` arm. The same candidate judged with the
   approach straight down the camera axis is the ``four_dof`` arm (paired: same state, same
   rectangle). The baselines pick on the same state, each from the candidates it has not yet
   failed on there: ``random`` (a uniformly random candidate), ``topmost`` (the candidate nearest
   the camera), ``analytic`` (no network: the candidate with the sampler's best friction margin);
   all three approach perpendicular to the stroke and as upward as possible, from the depth alone
   (:func:`analytic_approach`). With ``collision_check`` each arm of the model tries first the
   candidates whose gripper, on that arm's approach, hits nothing seen in the depth
   (:mod:`model.collision`); the 4-DoF arm then walks an order of its own, so an attempt pairs
   the two arms on the same state but not always on the same candidate; the 6-DoF arm's grasp is
   then judged straight down as well (``four_dof_same``: the paper's 4-DoF, the same grasp). With
   ``vertical_fallback`` the 6-DoF arm comes straight down where only its predicted approach is
   blocked in the depth.
3. **The 6-DoF arm drives the heap.** After its success the picked part is removed, the rest
   settles again in MuJoCo (:func:`sim.heap.settle_from`) and the new state is captured (a new
   render, new noise). After its failure the failed candidate is excluded from that state and the
   next attempt is made on the same state. A heap ends when the bin is empty, after
   ``max_failures`` consecutive failures, when no candidate is left, or after ``max_attempts``.
   With ``shake_when_blocked`` the 6-DoF arm never tries a candidate the check finds blocked: when
   none free is left on a state the bin is shaken and captured again (a new state, no attempt),
   and ``max_shakes`` shakes in a row without a pick end the heap (``blocked``). The 4-DoF arm
   follows the same rule: on an attempt where it has no free candidate left it abstains
   (``four_dof`` None; its rate is over the attempts it made, discordant counts pair only attempts
   both arms made). It is judged on the 6-DoF arm's attempts only, so a shake while it still had
   a free candidate (``four_free_left`` in the state row, ``shakes_with_four_free`` in the
   summary) costs it a chance it would have had. With ``min_score`` too, a candidate the model
   scores below it is not free either, for both arms: the cell shakes rather than trying a grasp
   its own model doubts (a real cell's "minimum grasp quality"). The rate then counts fewer,
   surer attempts, so read it with the clearance and the shakes per pick beside it.
4. **Ceilings** (per state, from the ground-truth labels of every sampled candidate,
   :meth:`sim.labels.SceneLabeller.label`): is there any candidate that succeeds with its best
   approach (``ceiling_six_dof``) / straight down (``ceiling_four_dof``); and the counts behind
   ``vertical_fails_share`` (of the candidates feasible by the perpendicular route, the share
   whose straight-down approach fails: how often the paper's mechanism is present).
   With ceilings, each attempt row also says whether the candidate chosen is feasible at all
   (``chosen_feasible``: with its best approach, by the ground truth), and the summary gives the
   share (what a perfect approach would reach: the choice's, stage 1's, part of the result).
   ``ceiling_six_dof`` is over every state, shaken ones too; ``ceiling_six_dof_attempted`` weighs
   each 6-DoF attempt's state, the bound to hold its rate against (``six_dof_of_ceiling``).
5. **Approach errors** (with ceilings, per state): for every candidate with a labelled approach
   (the most upward successful one perpendicular to the stroke), the angle between it and the
   model's predicted approach, the analytic direction (:func:`analytic_approach`) and the lift of
   the crop-centre dot in the model's representation (for version 2, crop-orthographic, that is
   the analytic direction itself; for version 1 the viewing ray's); also where the analytic
   direction collides by the ground truth (``approach_error_deg`` in :func:`summarise`).

Rows (:func:`evaluate_heap`): one ``state`` row per heap state, one ``attempt`` row per attempt,
one ``heap`` row when the heap ends; with ``rows_path`` they are appended as JSON lines as each
heap finishes (after a ``config`` line), and a run given the same file resumes: heaps with a
``heap`` row are not run again. :func:`summarise` turns rows into the per-part table, with 95 %
intervals from a bootstrap over heaps (:func:`bootstrap_ci`: attempts within one heap are
correlated, so heaps are resampled, not attempts); ``lead`` is the 6-DoF rate minus the 4-DoF
rate and ``lead_ci`` its interval, both arms resampled on the same heaps
(:func:`bootstrap_lead_ci`).
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from model.collision import CollisionCheckConfig
from model.gripper import Gripper
from store.errors import ConfigError

#: the four procedural parts of sim.parts (two small, two wide)
PARTS = ("tee", "bracket", "flange", "channel")
#: with ``turn_approach``: how many of a state's best-scored candidates get their approach turned
TURN_TOP = 40
#: arms judged on every attempt: the model's pick (two approaches) and the baselines
BASELINES = ("random", "topmost", "analytic")
#: the model's arms: 6-DoF; 4-DoF on its own order (with the check: the candidates free straight down
#: first); 4-DoF on the 6-DoF arm's very grasp, straight down (the paper's baseline)
MODEL_ARMS = ("six_dof", "four_dof", "four_dof_same")
ARMS = (*MODEL_ARMS, *BASELINES)
#: the suffix of an attempt row's fields that describe the 4-DoF arm's own candidate (``candidate_four``, ...)
OWN_FOUR = "_four"


@dataclass(frozen=True)
class EvaluateConfig:
    """parts: names (or mesh paths) for :func:`sim.parts.get_part`; heaps: heaps per part;
    max_failures: consecutive failures that end a heap; max_attempts: attempts per heap at most
    (0: no limit but the others); seed: base seed of the held-out heaps; count_min / count_max:
    parts per heap; workers: processes (each scores on one CPU thread); max_candidates: the
    sampler's cap; ceilings: label every candidate of every state (the ceilings and
    ``vertical_fails_share``; about a second per state); bootstrap: resamples of the intervals;
    collision_check: both arms of the model try first the candidates whose gripper, on the arm's
    approach, hits nothing seen in the depth (:mod:`model.collision`, with ``check``'s settings);
    vertical_fallback (with the check): where the predicted approach hits something seen and the
    approach straight down does not, the 6-DoF arm comes straight down; shake_when_blocked (with
    the check): when the 6-DoF arm has no candidate left on a state that the check finds free, the
    bin is shaken (every part kicked at ``shake_speed_m_s`` and spun at up to ``shake_spin_rad_s``,
    :func:`sim.heap.shake_velocities`, then settled in MuJoCo) and captured again instead of
    trying a candidate it sees collide; after ``max_shakes`` shakes in a row without a pick the
    heap ends (``blocked``); min_score (with shaking): a candidate scored below it counts as not
    free for both arms (the bin is shaken rather than trying a grasp the model itself doubts; None:
    every score is tried)."""

    parts: tuple[str, ...] = PARTS
    heaps: int = 12
    max_failures: int = 3
    max_attempts: int = 0
    seed: int = 900_001
    count_min: int = 20
    count_max: int = 25
    workers: int = 1
    max_candidates: int = 1000
    ceilings: bool = True
    bootstrap: int = 2000
    collision_check: bool = False
    turn_approach: bool = False
    vertical_fallback: bool = False
    shake_when_blocked: bool = False
    max_shakes: int = 2
    shake_speed_m_s: float = 0.6
    shake_spin_rad_s: float = 6.0
    min_score: float | None = None
    check: CollisionCheckConfig = field(default_factory=CollisionCheckConfig)

    def __post_init__(self) -> None:
        if not self.parts:
            raise ConfigError("evaluate: need at least one part")
        for key in ("heaps", "max_failures", "workers", "max_candidates", "bootstrap"):
            if getattr(self, key) < 1:
                raise ConfigError(f"evaluate: {key} must be >= 1, got {getattr(self, key)}")
        for name in ("turn_approach", "vertical_fallback", "shake_when_blocked"):
            if getattr(self, name) and not self.collision_check:
                raise ConfigError(f"evaluate: {name} needs collision_check (it looks for a free approach)")
        if self.max_shakes < 1 or not (self.shake_speed_m_s > 0 and self.shake_spin_rad_s >= 0):
            raise ConfigError(
                "evaluate: need max_shakes >= 1, shake_speed_m_s > 0 and shake_spin_rad_s >= 0, got "
                f"{self.max_shakes}, {self.shake_speed_m_s}, {self.shake_spin_rad_s}"
            )
        if self.max_attempts < 0:
            raise ConfigError(f"evaluate: max_attempts must be >= 0, got {self.max_attempts}")
        if self.min_score is not None:
            if not self.shake_when_blocked:
                raise ConfigError("evaluate: min_score needs shake_when_blocked (below it the bin is shaken)")
            if not 0.0 < self.min_score < 1.0:
                raise ConfigError(f"evaluate: min_score must be in (0, 1), got {self.min_score}")
        if not 1 <= self.count_min <= self.count_max:
            raise ConfigError(f"evaluate: need 1 <= count_min <= count_max, got {self.count_min}, {self.count_max}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["parts"] = list(self.parts)
        return d

    def run_key(self) -> dict[str, Any]:
        """What a resumed run must share with the rows file (heaps and workers may differ; the
        check's settings only where the check is on)."""
        key = {k: v for k, v in self.to_dict().items() if k not in ("heaps", "workers", "bootstrap")}
        for name in ("collision_check", "turn_approach", "vertical_fallback", "shake_when_blocked"):
            if not getattr(self, name):  # older rows files resume
                del key[name]
        if not self.shake_when_blocked:
            for name in ("max_shakes", "shake_speed_m_s", "shake_spin_rad_s"):
                del key[name]
        if self.min_score is None:
            del key["min_score"]
        if not self.collision_check:
            del key["check"]
        return key


def _part_seed(config: EvaluateConfig, part_index: int) -> int:
    return config.seed + 7919 * part_index


def analytic_approach(candidates: Any, length_m: float) -> np.ndarray:
    """(N, 3) approach vectors from the depth alone: perpendicular to each stroke and as close to
    straight back up the camera axis as that allows (``v = [0, 0, -L]`` minus its stroke component)."""
    from model.approach import four_dof_approach, remove_stroke_component

    n = len(candidates)
    return remove_stroke_component(
        four_dof_approach(n, length_m), candidates.closing_m, candidates.center_m.astype(np.float64), length_m
    )


def baseline_order(name: str, candidates: Any, rng: np.random.Generator) -> np.ndarray:
    """The order a baseline tries the candidates of one state in (best first)."""
    n = len(candidates)
    if name == "random":
        return rng.permutation(n)
    if name == "topmost":
        return np.argsort(candidates.center_m[:, 2], kind="stable")
    if name == "analytic":
        return np.argsort(-candidates.quality, kind="stable")
    raise ValueError(f"unknown baseline {name!r}")


class HeapRun:
    """One held-out heap being emptied (see the module docstring); :meth:`run` returns its rows.

    scene_dir: where to write every state's scene (for a pick log), or None.
    """

    def __init__(
        self, part_name: str, part_index: int, heap_index: int, config: EvaluateConfig, model: Any,
        gripper: Gripper, scene_dir: Path | None = None,
    ) -> None:  # fmt: skip
        from sim.bin import STANDARD_BIN
        from sim.camera import ENSENSO_N35_150457
        from sim.heap import HeapConfig
        from sim.parts import get_part
        from sim.synth import ViewConfig, make_scene, scene_rng

        self.part_name, self.heap_index, self.config = part_name, heap_index, config
        self.model, self.gripper, self.scene_dir = model, gripper, scene_dir
        self.part = get_part(part_name)
        self.bin = STANDARD_BIN
        self.camera = ENSENSO_N35_150457
        self.heap_config = HeapConfig(count_min=config.count_min, count_max=config.count_max)
        seed = _part_seed(config, part_index)
        self.synth = make_scene(self.part, self.bin, self.heap_config, self.camera, ViewConfig(), seed=seed,
                                index=heap_index)  # fmt: skip
        self.T_world_object = np.asarray(self.synth.heap.T_world_object)
        self.capture_rng = scene_rng(seed + 1, heap_index)
        self.baseline_rng = scene_rng(seed + 2, heap_index)
        self.shake_rng = scene_rng(seed + 3, heap_index)
        self.object_grid = None
        self.timings: dict[str, float] = {"settle_s": 0.0, "render_s": 0.0, "state_s": 0.0, "ceiling_s": 0.0,
                                          "judge_s": 0.0}  # fmt: skip

    def _state(self, state: int) -> dict[str, Any]:
        """Sample, score and (with ceilings) label the current heap state."""
        from model.inference import score_candidates
        from model.sampling import SamplerConfig, sample_candidates
        from sim.dataset import bin_roi
        from sim.labels import LabelConfig, SceneLabeller

        t0 = time.perf_counter()
        synth = self.synth
        rendered = None if synth.geometry is None or synth.gt_image is None else (synth.geometry, synth.gt_image)
        labeller = SceneLabeller(synth.gt, self.gripper, LabelConfig(), object_grid=self.object_grid, rendered=rendered)
        self.object_grid = labeller.object_grid
        scene = self.synth.scene
        sampler = SamplerConfig(max_candidates=self.config.max_candidates)
        candidates = sample_candidates(scene, self.gripper, sampler, roi=bin_roi(self.synth.gt))
        if len(candidates):
            scores, crops = score_candidates(self.model, scene, candidates)
        else:
            scores, crops = np.zeros(0, np.float32), None
        t1 = time.perf_counter()
        self.timings["state_s"] += t1 - t0
        row: dict[str, Any] = {
            "kind": "state", "part": self.part_name, "heap": self.heap_index, "state": state,
            "parts_in_bin": len(self.T_world_object), "candidates": len(candidates),
        }  # fmt: skip
        predicted = None  # every candidate's predicted approach, decoded once when the check needs them all
        if self.config.collision_check and len(candidates):
            from model.inference import approach_for

            all_ = np.arange(len(candidates))
            predicted = approach_for(self.model, scene, candidates, all_, self.gripper, crops=crops).vector_m
        feasible = None
        if self.config.ceilings:
            labels = labeller.label(candidates)
            feasible = labels.feasible
            row.update(
                ceiling_six_dof=bool(labels.feasible.any()),
                ceiling_four_dof=bool(labels.feasible_4dof.any()),
                feasible=int(labels.feasible.sum()),
                feasible_6dof=int(labels.feasible_6dof.sum()),
                vertical_fails=int((labels.feasible_6dof & ~labels.feasible_4dof).sum()),
            )
            if crops is not None:
                row["approach_errors"] = self._approach_errors(labeller, candidates, labels, crops, predicted)
            self.timings["ceiling_s"] += time.perf_counter() - t1
        orders = self._model_orders(candidates, scores, predicted, row)
        if self.scene_dir is not None:
            from sim.synth import write_synth_scene

            name = f"{self.part_name}-h{self.heap_index:03d}-s{state:03d}.tif"
            write_synth_scene(self.scene_dir / name, self.synth)
            row["scene_file"] = name
        return {"row": row, "labeller": labeller, "candidates": candidates, "scores": scores, "crops": crops,
                "feasible": feasible, **orders}  # fmt: skip

    def _model_orders(
        self, candidates: Any, scores: np.ndarray, predicted: np.ndarray | None, row: dict[str, Any]
    ) -> dict[str, Any]:
        """The order each arm of the model tries the candidates in: ``six_order`` / ``four_order``
        (K,) indices, best score first; with ``collision_check`` (``predicted``: (N, 3) every
        candidate's predicted approach vector) the candidates whose gripper hits something seen in
        the depth on that arm's approach (the predicted one / straight down) go after the others,
        ``approach_v`` (N, 3) is the approach the 6-DoF arm uses (turned with ``turn_approach``;
        straight down with ``vertical_fallback`` where the predicted one hits something seen and
        straight down does not: ``vertical`` (N,) bool), ``free`` {"six", "four"}: how many
        candidates at the head of each order the check finds free (None without the check), and the
        state row counts them (``observed_free``); with ``min_score`` only those scored at least that
        count as free (the head of each order still: the free ones go best score first), and the row
        says so (``confident_free``)."""
        order = np.argsort(-scores, kind="stable")
        if predicted is None:
            return {"six_order": order, "four_order": order, "approach_v": None, "vertical": None, "free": None}
        from model.approach import four_dof_approach, gripper_poses
        from model.collision import blocked_only_on_first, free_first, observed_hits

        check = self.config.check
        scene = self.synth.scene
        v6 = predicted
        v4 = four_dof_approach(len(candidates), self.gripper.approach_length_m)
        centre = candidates.center_m.astype(np.float64)
        point_map = scene.point_map()
        hits = {
            arm: observed_hits(point_map, scene.camera, gripper_poses(centre, candidates.closing_m, v),
                               candidates.width_m, self.gripper, check)
            for arm, v in (("six", v6), ("four", v4))
        }  # fmt: skip
        if self.config.turn_approach:
            from model.collision import turn_until_free

            top = order[:TURN_TOP]
            turned, hits_turned = turn_until_free(point_map, scene.camera, centre[top], candidates.closing_m[top],
                                                  v6[top], candidates.width_m[top], self.gripper, check)  # fmt: skip
            row["turned"] = int((np.linalg.norm(turned - v6[top], axis=1) > 1e-9).sum())
            v6 = v6.copy()
            v6[top], hits["six"][top] = turned, hits_turned
        vertical = np.zeros(len(candidates), bool)
        if self.config.vertical_fallback:
            vertical = blocked_only_on_first(hits["six"], hits["four"], check)
            v6 = np.where(vertical[:, None], v4, v6)
            hits["six"] = np.where(vertical, hits["four"], hits["six"])
            row["vertical_fallback"] = int(vertical.sum())
        free = {arm: h <= check.max_hits for arm, h in hits.items()}
        row["observed_free"] = {arm: int(f.sum()) for arm, f in free.items()}
        if self.config.min_score is not None:
            free = {arm: f & (scores >= self.config.min_score) for arm, f in free.items()}
            row["confident_free"] = {arm: int(f.sum()) for arm, f in free.items()}
        return {
            "six_order": free_first(order, hits["six"], check),
            "four_order": free_first(order, hits["four"], check),
            "approach_v": v6,
            "vertical": vertical,
            "free": {arm: int(f.sum()) for arm, f in free.items()},
        }

    def _approach_errors(
        self, labeller: Any, candidates: Any, labels: Any, crops: Any, predicted: np.ndarray | None = None
    ) -> dict[str, list[float]]:
        """Angles (degrees, 0.01) between the labelled approach (the most upward successful one
        perpendicular to the stroke) of every candidate that has one and the model's, the analytic
        direction's and the crop-centre dot's; ``analytic_collides``: 1 where the analytic direction
        hits something on the way in (by the ground truth), else 0. ``predicted``: (N, 3) every
        candidate's predicted approach when decoded already (else decoded here for those labelled)."""
        from model.inference import approach_for, lift_crop_dots
        from model.metrics import angle_between_deg
        from sim.labels import REASONS

        index = np.flatnonzero(labels.feasible_6dof & np.isfinite(labels.approach_v).all(axis=1))
        if len(index) == 0:
            return {"model": [], "analytic": [], "center_dot": [], "analytic_collides": []}
        L = self.gripper.approach_length_m
        chosen = candidates.subset(index)
        truth = labels.approach_v[index]
        if predicted is not None:  # every candidate's, decoded already
            model_v = predicted[index]
        else:
            model_v = approach_for(self.model, self.synth.scene, candidates, index, self.gripper, crops=crops).vector_m
        analytic = analytic_approach(chosen, L)
        S = self.model.crop.size_px
        centre = np.full((len(index), 2), (S - 1) / 2.0)
        centre_v = lift_crop_dots(
            self.model, self.synth.scene, chosen, centre, crops.crop_to_image[index], self.gripper
        )
        verdict = labeller.judge(chosen, analytic)
        collides = np.asarray(verdict["reason"]) == REASONS.index("collision")
        return {
            name: np.round(angle_between_deg(v, truth), 2).tolist()
            for name, v in (("model", model_v), ("analytic", analytic), ("center_dot", centre_v))
        } | {"analytic_collides": collides.astype(int).tolist()}

    def _judge(self, labeller: Any, candidates: Any, index: int, v: np.ndarray) -> tuple[bool, str, int]:
        from sim.labels import REASONS

        verdict = labeller.judge(candidates.subset(np.array([index])), v.reshape(1, 3))
        return bool(verdict["success"][0]), REASONS[int(verdict["reason"][0])], int(verdict["instance"][0])

    def _approach(self, s: dict[str, Any], k: int) -> np.ndarray:
        """(1, 3) the model's predicted approach vector of candidate ``k`` of state ``s``."""
        from model.inference import approach_for

        if s["approach_v"] is not None:
            return s["approach_v"][k : k + 1]
        return approach_for(self.model, self.synth.scene, s["candidates"], [k], self.gripper, crops=s["crops"]).vector_m

    def _settle_and_capture(self, T_world_object: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Let the parts at ``T_world_object`` (N, 4, 4) settle in MuJoCo (from rest, or kicked with
        ``velocity`` (N, 6), :func:`sim.heap.settle_from`) and capture the new heap state."""
        from sim.heap import settle_from
        from sim.synth import capture

        t0 = time.perf_counter()
        heap = settle_from(self.part, self.bin, T_world_object, self.heap_config, velocity=velocity)
        self.T_world_object = np.asarray(heap.T_world_object)
        t1 = time.perf_counter()
        self.synth = capture(self.part, self.bin, self.T_world_object, self.camera, self.synth.gt.T_world_camera,
                             self.capture_rng)  # fmt: skip
        self.timings["settle_s"] += t1 - t0
        self.timings["render_s"] += time.perf_counter() - t1

    def _resettle(self, picked: int) -> None:
        """Take part ``picked`` out of the bin; the rest settle and are captured again."""
        self._settle_and_capture(np.delete(self.T_world_object, picked, axis=0))

    def _shake(self) -> None:
        """Shake the bin (:func:`sim.heap.shake_velocities`), let the parts settle, capture again."""
        from sim.heap import shake_velocities

        c = self.config
        kick = shake_velocities(len(self.T_world_object), self.shake_rng, c.shake_speed_m_s, c.shake_spin_rad_s)
        self._settle_and_capture(self.T_world_object, velocity=kick)

    def run(self) -> list[dict[str, Any]]:
        from model.approach import four_dof_approach

        c = self.config
        L = self.gripper.approach_length_m
        down = four_dof_approach(1, L)[0]  # (3,) the 4-DoF approach vector, straight down
        rows: list[dict[str, Any]] = []
        initial = len(self.T_world_object)
        attempt = state = failures = removed = shakes = shakes_in_row = 0
        stop = "empty"
        while True:
            if len(self.T_world_object) == 0:
                stop = "empty"
                break
            s = self._state(state)
            rows.append(s["row"])
            labeller, cands, scores = s["labeller"], s["candidates"], s["scores"]
            model_order = list(s["six_order"])
            four_order = np.asarray(s["four_order"])
            tried4: list[int] = []  # the 4-DoF arm's candidates on this state (without the check: the 6-DoF arm's)
            orders = {b: list(baseline_order(b, cands, self.baseline_rng)) for b in BASELINES}
            succeeded: set[str] = set()
            picked = -1
            free = s.get("free") or {"six": len(model_order), "four": len(four_order)}  # at the head of each order
            free_six, free4 = free["six"], four_order[: free["four"]]
            tried = 0
            shake = False
            while picked < 0:
                if c.max_attempts and attempt >= c.max_attempts:
                    stop = "max_attempts"
                    break
                if not model_order:
                    stop = "no_candidate"
                    break
                if c.shake_when_blocked and tried >= free_six:  # what is left collides with something seen
                    shake = shakes_in_row < c.max_shakes
                    if not shake:
                        stop = "blocked"
                    break
                tried += 1
                t0 = time.perf_counter()
                k = int(model_order.pop(0))
                left4 = four_order[~np.isin(four_order, tried4)]
                k4 = int(left4[0]) if len(left4) else k  # k itself unless the check orders the arms apart
                v6 = self._approach(s, k)
                six, reason6, instance = self._judge(labeller, cands, k, v6[0])
                four: bool | None
                if c.shake_when_blocked and k4 not in free4:  # the 4-DoF arm would shake too: it abstains
                    four, reason4 = None, "blocked"
                else:
                    tried4.append(k4)
                    four, reason4, _ = self._judge(labeller, cands, k4, down)
                tilt = float(np.degrees(np.arccos(np.clip(-v6[0, 2] / np.linalg.norm(v6[0]), -1, 1))))
                row: dict[str, Any] = {
                    "kind": "attempt", "part": self.part_name, "heap": self.heap_index, "state": state,
                    "attempt": attempt, **_grasp_fields(cands, scores, k), "approach_v": np.round(v6[0], 6).tolist(),
                    "tilt_deg": tilt, "six_dof": six, "four_dof": four, "reason_six": reason6, "reason_four": reason4,
                }  # fmt: skip
                if four is not None and k4 != k:  # the 4-DoF arm's own candidate
                    row.update(_grasp_fields(cands, scores, k4, OWN_FOUR))
                if four is not None and k4 == k:  # the paper's 4-DoF: the 6-DoF arm's grasp, straight down
                    row["four_dof_same"], row["reason_four_same"] = four, reason4
                else:
                    same, why_same, _ = self._judge(labeller, cands, k, down)
                    row["four_dof_same"], row["reason_four_same"] = same, why_same
                if s.get("vertical") is not None and s["vertical"][k]:  # the 6-DoF arm fell back to straight down
                    row["vertical_fallback"] = True
                if s.get("feasible") is not None:  # the chosen candidate with its best approach (the ceilings' labels)
                    row["chosen_feasible"] = bool(s["feasible"][k])
                for name in BASELINES:
                    order = orders[name]
                    if not order:  # none left, or it already succeeded on this state (not judged again)
                        row[name], row[f"reason_{name}"] = None, "done" if name in succeeded else "no_candidate"
                        continue
                    j = int(order[0])
                    ok, why, _ = self._judge(labeller, cands, j, analytic_approach(cands.subset(np.array([j])), L)[0])
                    row[name], row[f"reason_{name}"] = ok, why
                    if ok:
                        succeeded.add(name)
                        order.clear()  # one success per state: in its own run the heap would change now
                    else:
                        order.pop(0)
                self.timings["judge_s"] += time.perf_counter() - t0
                rows.append(row)
                attempt += 1
                if six and 0 <= instance < len(self.T_world_object):
                    picked = instance
                    failures = 0
                else:
                    failures += 1
                    if failures >= c.max_failures:
                        stop = "failures"
                        break
            if shake:
                s["row"]["shaken"] = True
                s["row"]["four_free_left"] = int(np.sum(~np.isin(free4, tried4)))
                shakes += 1
                shakes_in_row += 1
                state += 1
                self._shake()
                continue
            if picked < 0:
                break
            removed += 1
            state += 1
            shakes_in_row = 0
            self._resettle(picked)
        rows.append(
            {
                "kind": "heap", "part": self.part_name, "heap": self.heap_index, "parts_initial": initial,
                "removed": removed, "left": len(self.T_world_object), "attempts": attempt,
                "states": state + (1 if stop != "empty" else 0), "stop": stop, "shakes": shakes,
                "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
            }
        )  # fmt: skip
        return rows


def _grasp_fields(candidates: Any, scores: np.ndarray, k: int, suffix: str = "") -> dict[str, Any]:
    """The attempt row's fields of candidate ``k``: id, score, width (m), centre (m, camera frame),
    closing direction; ``suffix`` :data:`OWN_FOUR` names those of the 4-DoF arm's own candidate."""
    from store.candidates import id_to_hex

    return {
        f"candidate{suffix}": id_to_hex(int(candidates.ids[k])), f"score{suffix}": float(scores[k]),
        f"width{suffix}_m": float(candidates.width_m[k]),
        f"center{suffix}_m": np.round(candidates.center_m[k].astype(np.float64), 7).tolist(),
        f"closing{suffix}": np.round(candidates.closing_m[k], 7).tolist(),
    }  # fmt: skip


def evaluate_heap(
    part_name: str, part_index: int, heap_index: int, config: EvaluateConfig, model_path: str | None, gripper: Gripper,
    scene_dir: Path | None = None,
) -> list[dict[str, Any]]:  # fmt: skip
    """All rows of one held-out heap emptied (see the module docstring)."""
    import torch

    if config.workers > 1:
        torch.set_num_threads(1)
    return HeapRun(part_name, part_index, heap_index, config, cached_model(model_path), gripper, scene_dir).run()


def view_axis_lift(dot_uv: np.ndarray, grasps: Any, camera: Any, length_m: float) -> np.ndarray:
    """A diagnostic lift of predicted dots (not METHOD.md's): the dot's offset from the grasp centre,
    taken at the centre's depth, is the tilt away from the camera's z axis (not from the viewing
    ray): v = d - sqrt(L² - |d|²) z, then made perpendicular to the stroke. A dot at the crop
    centre then means "straight down the camera axis" wherever the grasp is in the image.

    dot_uv: (K, 2) image pixels; grasps: the K candidates  ->  (K, 3) approach vectors v.
    """
    from model.approach import remove_stroke_component

    P = grasps.center_m.astype(np.float64)
    Q = camera.lift(np.asarray(dot_uv, dtype=np.float64), P[:, 2])
    d = Q - P
    d[:, 2] = 0.0
    planar = np.minimum(np.linalg.norm(d, axis=1), 0.99 * length_m)
    d *= (planar / np.maximum(np.linalg.norm(d, axis=1), 1e-12))[:, None]
    v = d.copy()
    v[:, 2] = -np.sqrt(length_m**2 - planar**2)
    return remove_stroke_component(v, grasps.closing_m, P, length_m)


_MODELS: dict[str | None, Any] = {}


def cached_model(path: Path | str | None = None) -> Any:
    """The :class:`model.inference.GraspModel` at ``path`` (None: the default) on the CPU, loaded once per process."""
    from model.inference import load_model

    key = None if path is None else str(path)
    if key not in _MODELS:
        _MODELS[key] = load_model(key, device="cpu")
    return _MODELS[key]


# --- summary ---------------------------------------------------------------------------------------


def bootstrap_ci(
    successes: np.ndarray, attempts: np.ndarray, resamples: int = 2000, seed: int = 0, level: float = 0.95
) -> list[float] | None:
    """Percentile interval of the pooled rate sum(successes) / sum(attempts), resampling heaps.

    successes, attempts: (H,) per heap. Each resample draws H heaps with replacement (the
    attempts of one heap stay together: they are correlated); resamples with no attempt are
    dropped. None when there is no attempt at all.
    """
    s = np.asarray(successes, dtype=np.float64)
    a = np.asarray(attempts, dtype=np.float64)
    if len(a) == 0 or a.sum() == 0:
        return None
    idx = _heap_resamples(len(a), resamples, seed)
    total = a[idx].sum(axis=1)
    return _percentiles(s[idx].sum(axis=1)[total > 0] / total[total > 0], level)


def bootstrap_lead_ci(
    six: np.ndarray, four: np.ndarray, resamples: int = 2000, seed: int = 0, level: float = 0.95
) -> list[float] | None:
    """Percentile interval of the lead of the 6-DoF arm's pooled rate over the 4-DoF arm's, paired:
    each resample draws the same heaps for both arms.

    six, four: (H, 2) per heap, [successes, attempts] of that arm (each over its own judged
    attempts); resamples where either arm has no attempt are dropped. None when one arm has none.
    """
    s6, s4 = np.asarray(six, dtype=np.float64), np.asarray(four, dtype=np.float64)
    if len(s6) == 0 or s6[:, 1].sum() == 0 or s4[:, 1].sum() == 0:
        return None
    idx = _heap_resamples(len(s6), resamples, seed)
    sums6, sums4 = s6[idx].sum(axis=1), s4[idx].sum(axis=1)  # (R, 2) each
    both = (sums6[:, 1] > 0) & (sums4[:, 1] > 0)
    return _percentiles(sums6[both, 0] / sums6[both, 1] - sums4[both, 0] / sums4[both, 1], level)


def _heap_resamples(heaps: int, resamples: int, seed: int) -> np.ndarray:
    """(resamples, heaps) heap indices drawn with replacement."""
    return np.random.default_rng(seed).integers(0, heaps, size=(resamples, heaps))


def _percentiles(values: np.ndarray, level: float) -> list[float]:
    tail = (1 - level) / 2
    lo, hi = np.quantile(values, [tail, 1 - tail])
    return [round(float(lo), 4), round(float(hi), 4)]


def _rate(n: int, k: int) -> float | None:
    return round(k / n, 4) if n else None


def _judged(attempts: list[dict[str, Any]], arm: str) -> list[dict[str, Any]]:
    """The attempt rows on which ``arm`` was judged: a baseline that succeeded on a heap state is
    not judged again on that state (in a run of its own the heap would have changed)."""
    if arm in MODEL_ARMS:  # None: the arm abstained (it had nothing free, shake_when_blocked)
        return [r for r in attempts if r.get(arm) is not None]
    done: set[tuple[Any, Any]] = set()
    out = []
    for r in attempts:
        key = (r["heap"], r["state"])
        if r.get(arm) is None or key in done:
            continue
        out.append(r)
        if r[arm]:
            done.add(key)
    return out


def approach_error_summary(per_state: list[dict[str, list[float]]]) -> dict[str, Any] | None:
    """``{model, analytic, center_dot: {mean, p90}, count, where_analytic_collides: {... , count}}``
    of the approach errors (degrees) of every state's candidates with a labelled approach."""
    if not per_state:
        return None
    arrays = {k: np.concatenate([np.asarray(s[k], dtype=np.float64) for s in per_state]) for k in per_state[0]}
    collides = arrays.pop("analytic_collides").astype(bool)

    def stats(mask: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {"count": int(mask.sum())}
        for name, angles in arrays.items():
            chosen = angles[mask]
            out[name] = ({"mean": round(float(chosen.mean()), 2), "p90": round(float(np.percentile(chosen, 90)), 2)}
                         if len(chosen) else None)  # fmt: skip
        return out

    everything = np.ones(len(collides), bool)
    return {**stats(everything), "where_analytic_collides": stats(collides)}


def attempted_ceiling(attempts: list[dict[str, Any]], states: list[dict[str, Any]]) -> dict[str, float | None]:
    """The 6-DoF arm's rate against the ceiling of the states it attempted on.

    ``ceiling_six_dof`` counts every state, shaken ones too, while the rate counts attempts: here each
    of the arm's ``attempts`` (rows it was judged on) weighs its state's ceiling
    (``ceiling_six_dof_attempted``: the rate a chooser that always takes a feasible candidate where
    one exists would reach on these attempts) and ``six_dof_of_ceiling`` is the successes over that
    (issue 18's "0.9 x the ceiling").
    """
    ceiling = {(r["heap"], r["state"]): bool(r["ceiling_six_dof"]) for r in states}
    judged = [r for r in attempts if (r["heap"], r["state"]) in ceiling]
    if not judged:
        return {}
    reachable = sum(ceiling[(r["heap"], r["state"])] for r in judged)
    share = round(sum(bool(r["six_dof"]) for r in judged) / reachable, 4) if reachable else None
    return {"ceiling_six_dof_attempted": _rate(len(judged), reachable), "six_dof_of_ceiling": share}


def summarise(rows: list[dict[str, Any]], wide: dict[str, bool], resamples: int = 2000) -> dict[str, Any]:
    """Per-part table from the rows of :func:`evaluate_heap` (see :func:`evaluate`)."""
    per_part: dict[str, Any] = {}
    for name in dict.fromkeys(r["part"] for r in rows if "part" in r):
        mine = [r for r in rows if r.get("part") == name]
        attempts = [r for r in mine if r.get("kind", "attempt") == "attempt"]
        states = [r for r in mine if r.get("kind") == "state"]
        heaps_done = [r for r in mine if r.get("kind") == "heap"]
        heap_ids = sorted({r["heap"] for r in mine})
        n = len(attempts)
        out: dict[str, Any] = {"attempts": n, "heaps": len(heap_ids), "wide": bool(wide.get(name, False))}
        per_arm: dict[str, np.ndarray] = {}
        for arm in ARMS:
            if not any(arm in r for r in attempts):
                continue
            judged = _judged(attempts, arm)
            k = sum(bool(r[arm]) for r in judged)
            per_heap = np.array([[sum(bool(r[arm]) for r in judged if r["heap"] == h),
                                  sum(1 for r in judged if r["heap"] == h)] for h in heap_ids])  # fmt: skip
            per_arm[arm] = per_heap
            ci = bootstrap_ci(per_heap[:, 0], per_heap[:, 1], resamples) if len(per_heap) else None
            if arm in MODEL_ARMS:
                out[arm], out[f"{arm}_ci"], out[f"{arm}_successes"] = _rate(len(judged), k), ci, k
                if len(judged) < n:
                    out[f"{arm}_attempts"] = len(judged)
            else:
                out.setdefault("baselines", {})[arm] = {"rate": _rate(len(judged), k), "ci": ci, "successes": k,
                                                        "attempts": len(judged)}  # fmt: skip
        for four, suffix in (("four_dof", ""), ("four_dof_same", "_same")):  # issue 18's wide-part lead
            if suffix and four not in per_arm:  # rows written before the same-grasp arm existed
                continue
            out[f"discordant{suffix}"] = {
                "six_only": sum(r["six_dof"] is True and r.get(four) is False for r in attempts),
                "four_only": sum(r.get(four) is True and r["six_dof"] is False for r in attempts),
            }
            if out.get("six_dof") is not None and out.get(four) is not None:
                out[f"lead{suffix}"] = round(out["six_dof"] - out[four], 4)
                out[f"lead{suffix}_ci"] = bootstrap_lead_ci(per_arm["six_dof"], per_arm[four], resamples)
        if heaps_done:
            initial = sum(r["parts_initial"] for r in heaps_done)
            removed = sum(r["removed"] for r in heaps_done)
            out["clearance"] = {
                "parts_removed_share": _rate(initial, removed),
                "picks_per_heap": round(removed / len(heaps_done), 2),
                "stops": {s: sum(r["stop"] == s for r in heaps_done) for s in dict.fromkeys(r["stop"] for r in heaps_done)},
            }  # fmt: skip
            shaken = [r for r in states if r.get("shaken")]
            if shaken:
                out["clearance"]["shakes"] = len(shaken)
                out["clearance"]["shakes_per_pick"] = round(len(shaken) / max(removed, 1), 3)
                out["clearance"]["shakes_with_four_free"] = sum(r["four_free_left"] > 0 for r in shaken)
        judged = [r for r in states if "ceiling_six_dof" in r]
        if judged:
            out["ceiling_six_dof"] = _rate(len(judged), sum(r["ceiling_six_dof"] for r in judged))
            out["ceiling_four_dof"] = _rate(len(judged), sum(r["ceiling_four_dof"] for r in judged))
            out["states"] = len(judged)
            out["vertical_fails_share"] = _rate(
                sum(r["feasible_6dof"] for r in judged), sum(r["vertical_fails"] for r in judged)
            )
            out.update(attempted_ceiling(_judged(attempts, "six_dof"), judged))
        labelled = [r for r in attempts if "chosen_feasible" in r]
        if labelled:  # what a perfect approach would reach: how often stage 1 chose a feasible candidate
            out["chosen_feasible"] = _rate(len(labelled), sum(r["chosen_feasible"] for r in labelled))
        errors = approach_error_summary([r["approach_errors"] for r in states if "approach_errors" in r])
        if errors is not None:
            out["approach_error_deg"] = errors
        for arm in ("six_dof", "four_dof"):
            counts: dict[str, int] = {}
            for r in attempts:
                key = r[f"reason_{'six' if arm == 'six_dof' else 'four'}"]
                counts[key] = counts.get(key, 0) + 1
            out[f"outcomes_{arm}"] = counts
        if any("vertical_fallback" in r for r in states):  # the 6-DoF arm's attempts that came straight down
            out["vertical_fallback_share"] = _rate(n, sum(bool(r.get("vertical_fallback")) for r in attempts))
        tilts = [r["tilt_deg"] for r in attempts if "tilt_deg" in r]
        out["median_tilt_deg"] = round(float(np.median(tilts)), 2) if tilts else None
        per_part[name] = out
    return per_part


# --- the run ---------------------------------------------------------------------------------------


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a rows file; an incomplete last line (an interrupted write) is ignored."""
    rows = []
    lines = path.read_text(encoding="utf-8").splitlines() if path.exists() else []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if number == len(lines):
                break
            raise ConfigError(f"{path}:{number}: not a rows line (not JSON)") from None
    return rows


def pick_records(rows: list[dict[str, Any]], scene_folder: str, model_version: str) -> list[Any]:
    """Pick-log records (:mod:`store.picklog`) of attempt rows: the 6-DoF and the 4-DoF judgement
    of each attempt (two lines sharing ``attempt``), each pointing at its state's scene file.

    The executed grasp is logged as its pose (``T_camera_gripper``: the predicted approach for
    6-DoF, straight down for 4-DoF; the simulation's candidate id kept as ``sim_candidate_id``),
    so a pick import matches it to whatever the app's sampler finds there; rows written before
    they held the grasp's centre name the candidate instead."""
    from model.approach import four_dof_poses, six_dof_poses
    from store.picklog import PickRecord, cause_for_reason, parse_record

    scenes = {(r["part"], r["heap"], r["state"]): r.get("scene_file") for r in rows if r.get("kind") == "state"}
    now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    records = []
    for r in rows:
        if r.get("kind") != "attempt":
            continue
        scene = scenes.get((r["part"], r["heap"], r["state"]))
        if scene is None:
            continue
        own4 = OWN_FOUR if f"candidate{OWN_FOUR}" in r else ""  # the 4-DoF arm tried a candidate of its own
        for arm, approach, reason, key in (("six_dof", "6dof", r["reason_six"], ""),
                                           ("four_dof", "4dof", r["reason_four"], own4)):  # fmt: skip
            if r[arm] is None:  # the arm abstained (nothing free for it): no pick to log
                continue
            centre, closing, width = r.get(f"center{key}_m"), r.get(f"closing{key}"), r.get(f"width{key}_m")
            grasp: dict[str, Any] = {"candidate_id": r[f"candidate{key}"]}
            if centre is not None and closing is not None and width:
                c, d = np.array([centre]), np.array([closing])
                pose = six_dof_poses(c, d, np.array([r["approach_v"]])) if arm == "six_dof" else four_dof_poses(c, d)
                grasp = {"T_camera_gripper": pose[0]}
            record = PickRecord(
                scene=f"{scene_folder}/{scene}", outcome="success" if r[arm] else "failure",
                **grasp, width_m=width or None,
                failure_cause=None if r[arm] else cause_for_reason(reason), time=now, model_version=model_version,
                approach=approach, attempt=f"{r['part']}-h{r['heap']:03d}-a{r['attempt']:03d}",
                cycle=f"{r['part']}-h{r['heap']:03d}",
                extra={"part": r["part"], "heap": r["heap"], "state": r["state"], "sim_reason": reason,
                       "sim_candidate_id": r[f"candidate{key}"],
                       "score": None if r.get(f"score{key}") is None else round(r[f"score{key}"], 6),
                       "approach_v_m": r["approach_v"] if arm == "six_dof" else None},
            )  # fmt: skip
            records.append(parse_record(record.to_json()))  # validated: a line the reader accepts
    return records


def evaluate(
    config: EvaluateConfig,
    gripper: Gripper,
    model_path: Path | str | None = None,
    progress: bool = True,
    rows_path: Path | None = None,
    pick_log: Path | None = None,
) -> dict[str, Any]:
    """Run the experiment; returns ``{"per_part": ..., "config": ..., "model": ..., "seconds": ...}``.

    Heaps run interleaved over the parts (heap 0 of every part, then heap 1, ...). With
    ``rows_path`` every heap's rows are appended there as it finishes, and heaps already there are
    not run again (resume). With ``pick_log`` every attempt is appended there as pick-log lines and
    every state's scene is written to ``<log stem>_scenes/`` beside it.
    """
    from tqdm import tqdm

    from sim.parts import get_part
    from store.picklog import append_pick_lines

    wide = {name: get_part(name).wide for name in config.parts}
    path = None if model_path is None else str(model_path)
    header = {"kind": "config", **config.run_key(), "model": path or "model/default", "gripper": gripper.name}
    rows: list[dict[str, Any]] = []
    if rows_path is not None and rows_path.exists():
        old = read_rows(rows_path)
        first = next((r for r in old if r.get("kind") == "config"), None)
        if first is not None and first != header:
            differ = sorted(k for k in set(first) | set(header) if first.get(k) != header.get(k))
            raise ConfigError(
                f"{rows_path}: written by a run with other settings ({', '.join(differ)}); give a new --rows file"
            )
        done = {(r["part"], r["heap"]) for r in old if r.get("kind") == "heap"}
        rows = [r for r in old if r.get("kind") != "config" and (r.get("part"), r.get("heap")) in done]
    elif rows_path is not None:
        rows_path.parent.mkdir(parents=True, exist_ok=True)
        rows_path.write_text(json.dumps(header) + "\n")
    done = {(r["part"], r["heap"]) for r in rows if r.get("kind") == "heap"}
    jobs = [(name, i, h) for h in range(config.heaps) for i, name in enumerate(config.parts) if (name, h) not in done]
    scene_dir = None
    if pick_log is not None:
        scene_dir = pick_log.parent / f"{pick_log.stem}_scenes"
        scene_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    bar = tqdm(total=len(jobs), desc="evaluate-sim heaps", disable=not progress)

    def keep(new_rows: list[dict[str, Any]]) -> None:
        rows.extend(new_rows)
        if rows_path is not None:
            with rows_path.open("a", encoding="utf-8") as out:
                out.write("".join(json.dumps({**r, "wide": wide[r["part"]]}) + "\n" for r in new_rows))
        if pick_log is not None:
            append_pick_lines(pick_log, pick_records(new_rows, scene_dir.name if scene_dir else "", path or "default"))
        bar.update(1)

    try:
        if config.workers == 1:
            for name, i, h in jobs:
                keep(evaluate_heap(name, i, h, config, path, gripper, scene_dir))
        else:
            with ProcessPoolExecutor(max_workers=config.workers) as pool:
                futures = [
                    pool.submit(evaluate_heap, name, i, h, config, path, gripper, scene_dir) for name, i, h in jobs
                ]
                for future in futures:
                    keep(future.result())
    finally:
        bar.close()
    return {
        "per_part": summarise(rows, wide, config.bootstrap),
        "config": config.to_dict(),
        "model": path or "model/default",
        "gripper": gripper.name,
        "seconds": round(time.perf_counter() - started, 1),
        "resumed_heaps": len(done),
    }


def summarise_rows_file(path: Path | str) -> dict[str, Any]:
    """``{"per_part": ...}`` from a rows file written by :func:`evaluate` (complete or not)."""
    rows = [r for r in read_rows(Path(path)) if r.get("kind") != "config"]
    wide = {r["part"]: bool(r.get("wide", False)) for r in rows}
    return {"per_part": summarise(rows, wide), "rows": len(rows), "from": str(path)}
