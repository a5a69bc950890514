"""One held-out heap emptied pick by pick (:class:`HeapRun`, the protocol of :mod:`sim.evaluate`):
the 6-DoF arm drives the heap, every arm is judged on the same states, the heap's rows
(:mod:`sim.evaluate.rows`) come back when it ends."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from model.gripper import Gripper
from sim.evaluate.approach_errors import approach_errors
from sim.evaluate.arms import BASELINES, analytic_approach, baseline_order, grasp_of, model_orders
from sim.evaluate.config import EvaluateConfig, part_seed
from sim.evaluate.rows import AttemptRow, HeapRow, Record, StateRow


class HeapRun:
    """One held-out heap being emptied (see :mod:`sim.evaluate`); :meth:`run` returns its rows.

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
        seed = part_seed(config, part_index)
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
        """Sample, score and (with ceilings) label the current heap state: its ``row``
        (:class:`StateRow`), the ``labeller``, ``candidates``, ``scores`` (N,), ``crops``,
        ``feasible`` (N,) bool or None, and the arms' orders (:func:`sim.evaluate.arms.model_orders`)."""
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
        row = StateRow(part=self.part_name, heap=self.heap_index, state=state, parts_in_bin=len(self.T_world_object),
                       candidates=len(candidates))  # fmt: skip
        predicted = None  # every candidate's predicted approach, decoded once when the check needs them all
        if self.config.collision_check and len(candidates):
            from model.inference import approach_for

            all_ = np.arange(len(candidates))
            predicted = approach_for(self.model, scene, candidates, all_, self.gripper, crops=crops).vector_m
        feasible = None
        if self.config.ceilings:
            labels = labeller.label(candidates)
            feasible = labels.feasible
            row.ceiling_six_dof = bool(labels.feasible.any())
            row.ceiling_four_dof = bool(labels.feasible_4dof.any())
            row.feasible = int(labels.feasible.sum())
            row.feasible_6dof = int(labels.feasible_6dof.sum())
            row.vertical_fails = int((labels.feasible_6dof & ~labels.feasible_4dof).sum())
            if crops is not None:
                row.approach_errors = approach_errors(self.model, self.gripper, scene, labeller, candidates, labels,
                                                      crops, predicted)  # fmt: skip
            self.timings["ceiling_s"] += time.perf_counter() - t1
        orders = self._model_orders(candidates, scores, predicted, row)
        if self.scene_dir is not None:
            from sim.synth import write_synth_scene

            name = f"{self.part_name}-h{self.heap_index:03d}-s{state:03d}.tif"
            write_synth_scene(self.scene_dir / name, self.synth)
            row.scene_file = name
        return {"row": row, "labeller": labeller, "candidates": candidates, "scores": scores, "crops": crops,
                "feasible": feasible, **orders}  # fmt: skip

    def _model_orders(
        self, candidates: Any, scores: np.ndarray, predicted: np.ndarray | None, row: StateRow
    ) -> dict[str, Any]:
        """:func:`sim.evaluate.arms.model_orders` on the current heap state."""
        return model_orders(self.config, self.gripper, self.synth.scene, candidates, scores, predicted, row)

    def _judge(self, labeller: Any, candidates: Any, index: int, v: np.ndarray) -> tuple[bool, str, int]:
        """Candidate ``index`` with approach ``v`` (3,) by the ground truth: success, reason, the part touched."""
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

    def _judge_baselines(
        self, s: dict[str, Any], orders: dict[str, list[int]], succeeded: set[str]
    ) -> dict[str, tuple[bool | None, str]]:
        """Each baseline's verdict and reason for its next candidate on state ``s`` (None, ``done`` /
        ``no_candidate``: not judged); ``orders``: what each has left to try there (emptied by a
        success: one per state, in its own run the heap would change now), ``succeeded``: the
        baselines that succeeded there."""
        L = self.gripper.approach_length_m
        cands = s["candidates"]
        out: dict[str, tuple[bool | None, str]] = {}
        for name in BASELINES:
            order = orders[name]
            if not order:  # none left, or it already succeeded on this state (not judged again)
                out[name] = (None, "done" if name in succeeded else "no_candidate")
                continue
            j = int(order[0])
            ok, why, _ = self._judge(s["labeller"], cands, j, analytic_approach(cands.subset(np.array([j])), L)[0])
            out[name] = (ok, why)
            if ok:
                succeeded.add(name)
                order.clear()
            else:
                order.pop(0)
        return out

    def run(self) -> list[dict[str, Any]]:
        """Empty the heap; its rows' JSON objects (:mod:`sim.evaluate.rows`), in order."""
        from model.approach import four_dof_approach

        c = self.config
        L = self.gripper.approach_length_m
        down = four_dof_approach(1, L)[0]  # (3,) the 4-DoF approach vector, straight down
        rows: list[Record] = []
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
                if four is not None and k4 == k:  # the paper's 4-DoF: the 6-DoF arm's grasp, straight down
                    same, reason_same = four, reason4
                else:
                    same, reason_same, _ = self._judge(labeller, cands, k, down)
                base = self._judge_baselines(s, orders, succeeded)
                g = grasp_of(cands, scores, k)
                row = AttemptRow(
                    part=self.part_name, heap=self.heap_index, state=state, attempt=attempt, candidate=g.candidate,
                    score=g.score, width_m=g.width_m, center_m=g.center_m, closing=g.closing,
                    approach_v=np.round(v6[0], 6).tolist(), tilt_deg=tilt, six_dof=six, four_dof=four,
                    reason_six=reason6, reason_four=reason4, four_dof_same=same, reason_four_same=reason_same,
                    random=base["random"][0], reason_random=base["random"][1], topmost=base["topmost"][0],
                    reason_topmost=base["topmost"][1], analytic=base["analytic"][0], reason_analytic=base["analytic"][1],
                )  # fmt: skip
                if four is not None and k4 != k:  # the 4-DoF arm's own candidate
                    g4 = grasp_of(cands, scores, k4)
                    row.candidate_four, row.score_four, row.width_four_m = g4.candidate, g4.score, g4.width_m
                    row.center_four_m, row.closing_four = g4.center_m, g4.closing
                if s.get("vertical") is not None and s["vertical"][k]:  # the 6-DoF arm fell back to straight down
                    row.vertical_fallback = True
                if s.get("feasible") is not None:  # the chosen candidate with its best approach (the ceilings' labels)
                    row.chosen_feasible = bool(s["feasible"][k])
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
                s["row"].shaken = True
                s["row"].four_free_left = int(np.sum(~np.isin(free4, tried4)))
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
            HeapRow(
                part=self.part_name, heap=self.heap_index, parts_initial=initial, removed=removed,
                left=len(self.T_world_object), attempts=attempt, states=state + (1 if stop != "empty" else 0),
                stop=stop, shakes=shakes, timings_s={k: round(v, 3) for k, v in self.timings.items()},
            )
        )  # fmt: skip
        return [r.to_dict() for r in rows]


def evaluate_heap(
    part_name: str, part_index: int, heap_index: int, config: EvaluateConfig, model_path: str | None, gripper: Gripper,
    scene_dir: Path | None = None,
) -> list[dict[str, Any]]:  # fmt: skip
    """All rows of one held-out heap emptied (see :mod:`sim.evaluate`)."""
    import torch

    if config.workers > 1:
        torch.set_num_threads(1)
    return HeapRun(part_name, part_index, heap_index, config, cached_model(model_path), gripper, scene_dir).run()


_MODELS: dict[str | None, Any] = {}


def cached_model(path: Path | str | None = None) -> Any:
    """The :class:`model.inference.GraspModel` at ``path`` (None: the default) on the CPU, loaded once per process."""
    from model.inference import load_model

    key = None if path is None else str(path)
    if key not in _MODELS:
        _MODELS[key] = load_model(key, device="cpu")
    return _MODELS[key]
