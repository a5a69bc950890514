"""A pick log written from ``binpick predict --json``'s candidate ids imports with every line matched.

``predict``, the app and ``picks import`` sample a scene with one configuration
(:class:`annotator.factory.SceneSampling`), so the id predict prints is a candidate the app
shows and the import accepts: here through the two commands, on a synthetic sample scene with
its ground-truth sidecar (predict keeps the grasps inside the bin) and on one without.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from cli.main import main as binpick

SAMPLE_SCENES = Path(__file__).resolve().parents[2] / "sample_scenes"


def _copy_scene(stem: str, part: str, to: Path) -> Path:
    """The sample scene ``stem`` (with its sidecars and the part mesh its ground truth names) in ``to``."""
    for file in [*SAMPLE_SCENES.glob(f"{stem}.*"), *SAMPLE_SCENES.glob(f"{stem}_*"), SAMPLE_SCENES / f"{part}.gt.ply"]:
        shutil.copy(file, to / file.name)
    return to / f"{stem}.tif"


def _predict(capsys, scene: Path, *flags: str) -> dict:
    assert binpick(["predict", str(scene), "--json", "--top", "3", *flags]) == 0
    return json.loads(capsys.readouterr().out)


def _import(capsys, log: Path, db: Path) -> tuple[int, dict]:
    status = binpick(["picks", "import", str(log), "--db", str(db), "--json"])
    captured = capsys.readouterr()
    return status, (json.loads(captured.out) if status == 0 else {"error": captured.err})


@pytest.mark.parametrize(
    ("stem", "flags"),
    [("bracket-00000", ()), ("bracket-00000_top", ()), ("channel-00000", ("--max-candidates", "100"))],
)
def test_a_pick_log_of_predicts_candidate_ids_imports_with_every_line_matched(capsys, tmp_path, stem, flags):
    scene = _copy_scene(stem, stem.split("-")[0], tmp_path)
    result = _predict(capsys, scene, *flags)  # fewer candidates: the best of the app's
    assert result["sampling"] == "app" and len(result["grasps"]) == 3
    if "_top" not in stem:  # a synthetic heap: only grasps inside its bin are ranked
        assert result["roi"] == "ground-truth bin"
    lines = [
        {"scene": scene.name, "candidate_id": g["candidate"], "outcome": "success", "model_version": "default"}
        for g in result["grasps"]
    ]
    log = tmp_path / "picks.jsonl"
    log.write_text("".join(json.dumps(line) + "\n" for line in lines))
    status, imported = _import(capsys, log, tmp_path / "labels.db")
    assert status == 0, imported
    assert (imported["imported"], imported["matched"], imported["created"]) == (3, 3, 0)
    assert imported["skipped"] == [] and imported["scenes_added"] == 1


def test_sampling_flags_are_named_in_the_output(capsys, tmp_path):
    scene = _copy_scene("bracket-00000", "bracket", tmp_path)
    assert _predict(capsys, scene, "--guards.max-tilt-deg", "30")["sampling"] == "app"  # the approach, not the sampling
    assert _predict(capsys, scene, "--max-candidates", "5000")["sampling"] == "flags"
    assert _predict(capsys, scene, "--depth-max-m", "0.75")["sampling"] == "flags"
    assert binpick(["predict", str(scene), "--top", "1", "--depth-max-m", "0.75"]) == 0
    assert "binpick picks import" in capsys.readouterr().out
