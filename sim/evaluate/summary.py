"""The per-part table of a run (:func:`summarise`) from its rows (the JSON objects of
:mod:`sim.evaluate.rows`, as written or as read back from a rows file of any version)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sim.evaluate.arms import ARMS, MODEL_ARMS
from sim.evaluate.statistics import bootstrap_ci, bootstrap_lead_ci, rate

Row = dict[str, Any]


def judged(attempts: list[Row], arm: str) -> list[Row]:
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


def attempted_ceiling(attempts: list[Row], states: list[Row]) -> dict[str, float | None]:
    """The 6-DoF arm's rate against the ceiling of the states it attempted on.

    ``ceiling_six_dof`` counts every state, shaken ones too, while the rate counts attempts: here each
    of the arm's ``attempts`` (rows it was judged on) weighs its state's ceiling
    (``ceiling_six_dof_attempted``: the rate a chooser that always takes a feasible candidate where
    one exists would reach on these attempts) and ``six_dof_of_ceiling`` is the successes over that
    (issue 18's "0.9 x the ceiling").
    """
    ceiling = {(r["heap"], r["state"]): bool(r["ceiling_six_dof"]) for r in states}
    mine = [r for r in attempts if (r["heap"], r["state"]) in ceiling]
    if not mine:
        return {}
    reachable = sum(ceiling[(r["heap"], r["state"])] for r in mine)
    share = round(sum(bool(r["six_dof"]) for r in mine) / reachable, 4) if reachable else None
    return {"ceiling_six_dof_attempted": rate(len(mine), reachable), "six_dof_of_ceiling": share}


def _arm_rates(
    attempts: list[Row], heap_ids: list[Any], resamples: int
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Each arm's rate, interval and successes (the baselines under ``baselines``), and per arm
    the (H, 2) [successes, attempts] of every heap of ``heap_ids``."""
    out: dict[str, Any] = {}
    per_arm: dict[str, np.ndarray] = {}
    for arm in ARMS:
        if not any(arm in r for r in attempts):
            continue
        mine = judged(attempts, arm)
        k = sum(bool(r[arm]) for r in mine)
        per_heap = np.array([[sum(bool(r[arm]) for r in mine if r["heap"] == h),
                              sum(1 for r in mine if r["heap"] == h)] for h in heap_ids])  # fmt: skip
        per_arm[arm] = per_heap
        ci = bootstrap_ci(per_heap[:, 0], per_heap[:, 1], resamples) if len(per_heap) else None
        if arm in MODEL_ARMS:
            out[arm], out[f"{arm}_ci"], out[f"{arm}_successes"] = rate(len(mine), k), ci, k
            if len(mine) < len(attempts):
                out[f"{arm}_attempts"] = len(mine)
        else:
            out.setdefault("baselines", {})[arm] = {"rate": rate(len(mine), k), "ci": ci, "successes": k,
                                                    "attempts": len(mine)}  # fmt: skip
    return out, per_arm


def _leads(
    rates: dict[str, Any], attempts: list[Row], per_arm: dict[str, np.ndarray], resamples: int
) -> dict[str, Any]:
    """The discordant counts and the 6-DoF arm's lead (with its paired interval) over each 4-DoF arm."""
    out: dict[str, Any] = {}
    for four, suffix in (("four_dof", ""), ("four_dof_same", "_same")):  # issue 18's wide-part lead
        if suffix and four not in per_arm:  # rows written before the same-grasp arm existed
            continue
        out[f"discordant{suffix}"] = {
            "six_only": sum(r["six_dof"] is True and r.get(four) is False for r in attempts),
            "four_only": sum(r.get(four) is True and r["six_dof"] is False for r in attempts),
        }
        if rates.get("six_dof") is not None and rates.get(four) is not None:
            out[f"lead{suffix}"] = round(rates["six_dof"] - rates[four], 4)
            out[f"lead{suffix}_ci"] = bootstrap_lead_ci(per_arm["six_dof"], per_arm[four], resamples)
    return out


def _clearance(heaps_done: list[Row], states: list[Row]) -> dict[str, Any]:
    """How much of the heaps was picked, why they ended, and the shakes."""
    initial = sum(r["parts_initial"] for r in heaps_done)
    removed = sum(r["removed"] for r in heaps_done)
    out = {
        "parts_removed_share": rate(initial, removed),
        "picks_per_heap": round(removed / len(heaps_done), 2),
        "stops": {s: sum(r["stop"] == s for r in heaps_done) for s in dict.fromkeys(r["stop"] for r in heaps_done)},
    }  # fmt: skip
    shaken = [r for r in states if r.get("shaken")]
    if shaken:
        out["shakes"] = len(shaken)
        out["shakes_per_pick"] = round(len(shaken) / max(removed, 1), 3)
        out["shakes_with_four_free"] = sum(r["four_free_left"] > 0 for r in shaken)
    return out


def _ceilings(labelled: list[Row], attempts: list[Row]) -> dict[str, Any]:
    """The ceilings of the ``labelled`` states, ``vertical_fails_share`` and the attempted ceiling."""
    return {
        "ceiling_six_dof": rate(len(labelled), sum(r["ceiling_six_dof"] for r in labelled)),
        "ceiling_four_dof": rate(len(labelled), sum(r["ceiling_four_dof"] for r in labelled)),
        "states": len(labelled),
        "vertical_fails_share": rate(
            sum(r["feasible_6dof"] for r in labelled), sum(r["vertical_fails"] for r in labelled)
        ),
        **attempted_ceiling(judged(attempts, "six_dof"), labelled),
    }


def summarise(rows: list[Row], wide: dict[str, bool], resamples: int = 2000) -> dict[str, Any]:
    """Per-part table from the rows of :func:`sim.evaluate.heap_run.evaluate_heap` (see
    :func:`sim.evaluate.run.evaluate`): ``{NAME: {...}}`` with ``attempts``, ``heaps``, ``wide``;
    per model arm its rate, ``*_ci`` (95 %, bootstrap over heaps), ``*_successes`` (and
    ``*_attempts`` where it was judged on fewer: it abstained); ``baselines: {NAME: {rate, ci,
    successes, attempts}}``; ``lead`` (6-DoF rate minus 4-DoF rate) and ``lead_ci`` (both arms
    resampled on the same heaps), ``discordant: {six_only, four_only}`` (and the same with
    ``_same`` against the 6-DoF arm's own grasp straight down); ``clearance: {parts_removed_share,
    picks_per_heap, stops, [shakes, shakes_per_pick, shakes_with_four_free]}``; with ceilings
    ``ceiling_six_dof`` / ``ceiling_four_dof`` (share of states where some candidate succeeds with
    its best approach / straight down, shaken states too), ``states``, ``vertical_fails_share``,
    ``ceiling_six_dof_attempted`` / ``six_dof_of_ceiling`` (:func:`attempted_ceiling`),
    ``chosen_feasible`` (the share of attempts whose candidate is feasible at all) and
    ``approach_error_deg`` (:func:`approach_error_summary`); ``outcomes_six_dof`` /
    ``outcomes_four_dof`` (attempts per reason), ``vertical_fallback_share``, ``median_tilt_deg``."""
    per_part: dict[str, Any] = {}
    for name in dict.fromkeys(r["part"] for r in rows if "part" in r):
        mine = [r for r in rows if r.get("part") == name]
        attempts = [r for r in mine if r.get("kind", "attempt") == "attempt"]
        states = [r for r in mine if r.get("kind") == "state"]
        heaps_done = [r for r in mine if r.get("kind") == "heap"]
        heap_ids = sorted({r["heap"] for r in mine})
        n = len(attempts)
        out: dict[str, Any] = {"attempts": n, "heaps": len(heap_ids), "wide": bool(wide.get(name, False))}
        rates, per_arm = _arm_rates(attempts, heap_ids, resamples)
        out.update(rates)
        out.update(_leads(out, attempts, per_arm, resamples))
        if heaps_done:
            out["clearance"] = _clearance(heaps_done, states)
        labelled = [r for r in states if "ceiling_six_dof" in r]
        if labelled:
            out.update(_ceilings(labelled, attempts))
        chosen = [r for r in attempts if "chosen_feasible" in r]
        if chosen:  # what a perfect approach would reach: how often stage 1 chose a feasible candidate
            out["chosen_feasible"] = rate(len(chosen), sum(r["chosen_feasible"] for r in chosen))
        errors = approach_error_summary([r["approach_errors"] for r in states if "approach_errors" in r])
        if errors is not None:
            out["approach_error_deg"] = errors
        for arm, reason in (("six_dof", "reason_six"), ("four_dof", "reason_four")):
            counts: dict[str, int] = {}
            for r in attempts:
                counts[r[reason]] = counts.get(r[reason], 0) + 1
            out[f"outcomes_{arm}"] = counts
        if any("vertical_fallback" in r for r in states):  # the 6-DoF arm's attempts that came straight down
            out["vertical_fallback_share"] = rate(n, sum(bool(r.get("vertical_fallback")) for r in attempts))
        tilts = [r["tilt_deg"] for r in attempts if "tilt_deg" in r]
        out["median_tilt_deg"] = round(float(np.median(tilts)), 2) if tilts else None
        per_part[name] = out
    return per_part


def summarise_rows_file(path: Path | str) -> dict[str, Any]:
    """``{"per_part": ...}`` from a rows file written by :func:`sim.evaluate.run.evaluate` (complete or not)."""
    from sim.evaluate.rows import read_rows

    rows = [r for r in read_rows(Path(path)) if r.get("kind") != "config"]
    wide = {r["part"]: bool(r.get("wide", False)) for r in rows}
    return {"per_part": summarise(rows, wide), "rows": len(rows), "from": str(path)}
