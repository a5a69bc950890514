"""Write ``sample_scenes/picks.jsonl``: one made-up robot attempt on each sample scene, with causes.

``python -m tools.sample_picks [OUT.jsonl]``. The scenes are read and sampled as ``binpick serve``
does (its reader, sampler and the default gripper), so the log's candidate ids are the app's. Per
scene an outcome is chosen from :data:`PLAN`; a ``collision`` goes to the candidate (of the 30 best
by sampler quality) whose straight-down approach sweeps the most cloud points, a ``success`` to
the best one sweeping none, the rest down the quality ranking. Collisions and misses are logged
as poses (``T_camera_gripper``), the others by ``candidate_id``, so both forms are in the log.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from annotator.factory import make_reader, make_sampler
from annotator.grasps import SamplerQualityScorer, build_scene_grasps
from cli.serve import SAMPLE_SCENES
from model.approach import four_dof_poses
from model.gripper import Gripper
from model.grippers import default_gripper_file
from store.candidates import id_to_hex
from store.picklog import PickRecord, write_pick_log
from store.read import find_scenes

#: outcome and cause per scene, in find_scenes order (cycled)
PLAN: list[tuple[str, str | None]] = [
    ("failure", "collision"),
    ("success", None),
    ("failure", "slipped"),
    ("success", None),
    ("failure", "missed"),
    ("failure", "dropped"),
    ("failure", "collision"),
    ("failure", "double_pick"),
]
SHORTLIST = 30


def make_records(folder: Path = SAMPLE_SCENES, out: Path | None = None) -> list[PickRecord]:
    """One :class:`PickRecord` per scene of ``folder`` (scene paths relative to ``out``'s folder)."""
    gripper = Gripper.load(default_gripper_file())
    reader, sampler = make_reader(), make_sampler(gripper)
    base = (out or folder / "picks.jsonl").parent.absolute()
    records = []
    for i, path in enumerate(find_scenes(folder)):
        scene = reader(path)
        c = sampler(scene)
        g = build_scene_grasps(scene, c, SamplerQualityScorer(gripper), gripper)
        top = np.argsort(-c.quality, kind="stable")[:SHORTLIST]
        poses = four_dof_poses(c.center_m[top].astype(np.float64), c.closing_m[top])
        hits = np.array([len(g.swept_points(T, float(c.width_m[j]))) for T, j in zip(poses, top, strict=True)])
        outcome, cause = PLAN[i % len(PLAN)]
        if cause == "collision":
            k = int(np.argmax(hits))
        elif outcome == "success":
            k = int(np.flatnonzero(hits == 0)[0]) if (hits == 0).any() else 0
        else:
            k = min(2 + i, len(top) - 1)
        j = int(top[k])
        pose = {"T_camera_gripper": poses[k], "width_m": round(float(c.width_m[j]), 5)}
        grasp = pose if cause in ("collision", "missed") else {"candidate_id": str(id_to_hex(int(c.ids[j])))}
        part = path.name.split("-")[0]
        records.append(
            PickRecord(
                scene=str(Path(path).absolute().relative_to(base)),
                outcome=outcome,
                failure_cause=cause,
                time=f"2026-12-16T09:{i:02d}:00.000Z",
                model_version="default",
                approach="6dof",
                attempt=i + 1,
                cycle=f"sample-{part}",
                extra={"part": part, "swept_points_4dof": int(hits[k])},
                **{k2: v for k2, v in grasp.items()},  # type: ignore[arg-type]
            )
        )
    return records


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else SAMPLE_SCENES / "picks.jsonl"
    records = make_records(SAMPLE_SCENES, out)
    write_pick_log(out, records)
    print(f"{out}: {len(records)} attempts")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
