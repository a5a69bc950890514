"""``binpick db label-from-ground-truth``: sample scenes labelled from their ground truth into a
database, with the app's candidate ids, planted label errors where asked, bad input as one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import cli.db
from annotator.factory import make_sampler
from cli.main import main
from cli.serve import DEFAULT_GRIPPER
from model.gripper import Gripper
from sim.ground_truth import read_ground_truth
from sim.ground_truth_labels import OPERATOR, REASONS, SOURCE, FlipConfig, plant_flips, scene_rng, stratum_mask
from sim.labels import LabelConfig, SceneLabeller
from store.candidates import hex_to_id
from store.db import LabelStore
from store.read import read_scene

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_scenes"
TEE, BRACKET = SAMPLES / "tee-00000.tif", SAMPLES / "bracket-00000.tif"


def label(db: Path, *scenes: Path, extra: tuple[str, ...] = ()) -> dict:
    argv = ["label-from-ground-truth", *map(str, scenes), "--db", str(db), *extra]
    args = cli.db.tyro.extras.subcommand_cli_from_dict(cli.db.SUBCOMMANDS, args=argv)
    assert isinstance(args, cli.db.LabelFromGroundTruth)
    return cli.db.label_from_ground_truth(args)


@pytest.fixture(scope="module")
def flipped(tmp_path_factory) -> dict:
    """Tee and bracket labelled, a third of their truly feasible candidates flipped."""
    db = tmp_path_factory.mktemp("gt") / "labels.db"
    summary = label(db, TEE, BRACKET, extra=("--flip-rate", "0.34", "--flip-where", "feasible", "--seed", "3"))
    return {"db": db, "summary": summary}


@pytest.fixture(scope="module")
def tee_truth():
    gripper = Gripper.load(DEFAULT_GRIPPER)
    scene = read_scene(TEE)
    candidates = make_sampler(gripper)(scene)
    truth = SceneLabeller(read_ground_truth(TEE), gripper, LabelConfig()).label(candidates)
    return scene, candidates, truth


def test_every_candidate_is_labelled_by_ground_truth_with_the_apps_ids(flipped, tee_truth):
    scene, candidates, _ = tee_truth
    with LabelStore.open(flipped["db"], create=False) as store:
        events = store.events()
        stored = store.current_labels(scene.scene_id, operator=OPERATOR)
    assert {e.operator for e in events} == {OPERATOR} and {e.source for e in events} == {SOURCE}
    assert len(events) == flipped["summary"]["candidates"] == flipped["summary"]["label_events"]
    assert set(stored) == set(candidates.ids.tolist())  # the ids binpick serve's sampler gives


def test_labels_are_the_ground_truth_except_the_planted_flips(flipped, tee_truth):
    scene, candidates, truth = tee_truth
    tee = next(s for s in flipped["summary"]["scenes"] if s["scene_id"] == scene.scene_id)
    flips = {hex_to_id(h) for h in tee["flipped_ids"]}
    with LabelStore.open(flipped["db"], create=False) as store:
        stored = store.current_labels(scene.scene_id, operator=OPERATOR)
    for cid, feasible in zip(candidates.ids.tolist(), truth.feasible.tolist(), strict=True):
        expected = feasible != (cid in flips)
        assert stored[cid] == ("feasible" if expected else "infeasible")
    assert flips, "a third of the tee's feasible candidates should have been flipped"
    assert flips <= set(candidates.ids[truth.feasible].tolist())  # only the chosen stratum
    assert tee["in_stratum"] == int(truth.feasible.sum()) and tee["flipped"] == len(flips)


def test_without_flips_labels_equal_the_ground_truth(tmp_path, tee_truth):
    scene, _, truth = tee_truth
    summary = label(tmp_path / "clean.db", TEE)
    assert summary["flipped"] == 0 and summary["feasible"] == int(truth.feasible.sum())
    with LabelStore.open(tmp_path / "clean.db", create=False) as store:
        stored = store.current_labels(scene.scene_id)
    assert sum(v == "feasible" for v in stored.values()) == int(truth.feasible.sum())


def test_flips_are_seeded_per_scene_and_nest_with_the_rate():
    stratum = np.arange(1000) % 3 == 0
    a = plant_flips(stratum, 0.3, scene_rng(5, "scene-a"))
    assert np.array_equal(a, plant_flips(stratum, 0.3, scene_rng(5, "scene-a")))
    assert not np.array_equal(a, plant_flips(stratum, 0.3, scene_rng(6, "scene-a")))
    assert not np.array_equal(a, plant_flips(stratum, 0.3, scene_rng(5, "scene-b")))
    assert not (a & ~stratum).any() and 0.2 < a[stratum].mean() < 0.4
    more = plant_flips(stratum, 0.6, scene_rng(5, "scene-a"))
    assert not (a & ~more).any()
    assert np.array_equal(plant_flips(stratum, 1.0, scene_rng(5, "x")), stratum)
    assert not plant_flips(stratum, 0.0, scene_rng(5, "x")).any()


def test_strata_are_reasons_causes_or_any():
    reason = np.array([0, 1, 7, 7])
    assert stratum_mask("any", reason, None).all()
    assert stratum_mask("collision", reason, None).tolist() == [False, False, True, True]
    assert stratum_mask("feasible", reason, None).tolist() == [True, False, False, False]
    flags = {"near_border": np.array([True, False, True, False])}
    assert stratum_mask("near_border", reason, flags).tolist() == [True, False, True, False]
    assert REASONS[7] == "collision"


def test_json_summary_on_stdout(tmp_path, capsys):
    db = tmp_path / "new" / "labels.db"
    assert main(["db", "label-from-ground-truth", str(BRACKET), "--db", str(db), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["operator"] == "ground-truth" and got["source"] == "synthetic" and got["flipped"] == 0
    assert got["scenes"][0]["candidates"] == got["label_events"] > 0 and db.is_file()


@pytest.mark.parametrize(
    "extra, scene, message",
    [
        (("--flip-rate", "1.5"), BRACKET, "--flip-rate"),
        (("--flip-rate", "0.1", "--flip-where", "elsewhere"), BRACKET, "--flip-where 'elsewhere'"),
        (("--flip-where", "collision"), BRACKET, "--flip-rate"),
        ((), SAMPLES / "tee-00000_top.tif", "no ground-truth sidecar"),
        ((), SAMPLES / "nothing-here.tif", "no such file"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, extra, scene, message):
    db = tmp_path / "labels.db"
    assert main(["db", "label-from-ground-truth", str(scene), "--db", str(db), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not db.exists()


def test_flip_config_refuses_nan():
    with pytest.raises(Exception, match="flip-rate"):
        FlipConfig(rate=float("nan"))
