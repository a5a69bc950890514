"""``binpick retrain``, ``binpick report`` and ``binpick export`` on a temporary database:
JSON output, the models / predictions / exports rows they leave, and bad input as one line."""

from __future__ import annotations

import json

import pytest

import cli.export
import cli.report
import cli.retrain
from cli.main import main
from store.db import LabelStore
from tests.annotator.labelled_db import labelled_db, tiny_checkpoint


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    db = labelled_db(folder / "db", scenes=4)
    db.store.close()
    parent = tiny_checkpoint(folder / "parent")
    return folder, db.path, parent


def run_json(module, argv, capsys):
    capsys.readouterr()
    assert module.main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def retrained(trained):
    folder, db, parent = trained
    argv = ["--db", str(db), "--parent", str(parent), "--out", str(folder / "m1"), "--epochs", "1", "--quiet"]
    return cli.retrain.run(cli.retrain.tyro.cli(cli.retrain.RetrainArgs, args=argv))


def test_retrain_json_names_the_new_version_and_its_parent(trained, retrained):
    _, db, _ = trained
    assert retrained["labels"]["labelled"] == 48 and retrained["predictions"] == 48
    with LabelStore.open(db, create=False) as store:
        child = store.model(retrained["version"])
        assert child.parent_version == retrained["parent_version"]
        assert store.stats()["predictions"][retrained["version"]] == 48


def test_retrain_prints_a_text_summary(trained, capsys):
    folder, db, parent = trained
    capsys.readouterr()
    argv = ["--db", str(db), "--parent", str(parent), "--out", str(folder / "m2"), "--epochs", "1", "--quiet"]
    assert cli.retrain.main([*argv, "--threads", "1", "--no-score"]) == 0
    out = capsys.readouterr().out
    assert "split by scene" in out and "held out: AP" in out and "predictions stored: 0" in out


def test_retrain_without_parent_fine_tunes_the_newest_registered_model(trained, retrained, capsys):
    folder, db, _ = trained
    got = run_json(cli.retrain, ["--db", str(db), "--out", str(folder / "m3"), "--epochs", "1", "--no-score"], capsys)
    with LabelStore.open(db, create=False) as store:
        newest = [m for m in store.models() if m.version != got["version"]][-1]
    assert got["parent_version"] == newest.version


def test_retrain_out_creates_its_parent_folders(trained, capsys):
    folder, db, parent = trained
    out = folder / "models" / "deeper" / "m4"
    argv = ["--db", str(db), "--parent", str(parent), "--out", str(out), "--epochs", "1", "--no-score", "--quiet"]
    got = run_json(cli.retrain, argv, capsys)
    assert (out / "model.json").is_file() and got["checkpoint"] == str(out)


def test_retrain_with_one_labelled_scene_refuses_and_says_how_many_are_needed(tmp_path, trained, capsys):
    one = labelled_db(tmp_path / "one", scenes=1)
    one.store.close()
    out = tmp_path / "new" / "m"
    argv = ["retrain", "--db", str(one.path), "--parent", str(trained[2]), "--out", str(out), "--epochs", "1"]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "1 labelled scene(s)" in err and "at least 2 labelled scenes" in err and "\n" not in err
    assert not out.exists() and not out.parent.exists()
    with LabelStore.open(one.path, create=False) as store:
        assert store.models() == []


def test_report_json_has_confusion_causes_and_label_errors(trained, retrained, capsys):
    _, db, _ = trained
    got = run_json(cli.report, ["--db", str(db), "--model", retrained["checkpoint"]], capsys)
    assert set(got["confusion"]) == {"true_positive", "false_positive", "false_negative", "true_negative"}
    assert {"missing_depth", "near_border", "touching_neighbours", "tilted_surface", "width_near_limit"} <= set(
        got["causes"]
    )
    assert got["counts"]["candidates"] == retrained["split"]["validation"]["crops"]
    capsys.readouterr()
    assert cli.report.main(["--db", str(db), "--model", retrained["checkpoint"], "--all"]) == 0
    assert "likely label errors" in capsys.readouterr().out
    folds = ["--folds", "2", "--fold-epochs", "1", "--threads", "1"]
    cv = run_json(cli.report, ["--db", str(db), "--model", retrained["checkpoint"], *folds], capsys)
    assert cv["counts"]["candidates"] == 48 and "out-of-fold" in cv["scope"]


def test_export_npz_and_cornell(trained, retrained, capsys):
    folder, db, _ = trained
    npz = run_json(
        cli.export, ["--db", str(db), "--out", str(folder / "ex"), "--model", retrained["checkpoint"]], capsys
    )
    assert npz["count"] == 48 and (folder / "ex" / "stage1" / "shard-00000.npz").is_file()
    manifest = json.loads((folder / "ex" / "manifest.json").read_text())
    assert manifest["model"]["version"] == retrained["version"]
    cornell = run_json(cli.export, ["--db", str(db), "--out", str(folder / "c"), "--format", "cornell"], capsys)
    assert cornell["count"] == 48
    one = ["--db", str(db), "--format", "cornell", "--scene"]
    by_path = run_json(cli.export, [*one, str(folder / "db" / "box-1.png"), "--out", str(folder / "c1")], capsys)
    with LabelStore.open(db, create=False) as store:
        box1 = next(r.scene_id for r in store.scenes() if r.path.name == "box-1.png")
    by_prefix = run_json(cli.export, [*one, box1[:6], "--out", str(folder / "c2")], capsys)
    assert by_path["count"] == by_prefix["count"] == 12
    assert json.loads((folder / "c2" / "manifest.json").read_text())["scene_filter"] == box1
    with LabelStore.open(db, create=False) as store:
        assert {e.what for e in store.exports()} >= {"binpick-labelled-crops", "binpick-cornell-rectangles"}


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["retrain", "--db", "{tmp}/none.db", "--out", "{tmp}/m"], "none.db: no database here"),
        (["retrain", "--db", "{empty}", "--parent", "{parent}", "--out", "{tmp}/m"], "no labelled candidates in DB"),
        (["retrain", "--db", "{empty}", "--scratch", "--out", "{tmp}/m"], "--scratch needs --gripper"),
        (["retrain", "--db", "{empty}", "--parent", "{tmp}", "--out", "{tmp}/m"], "not a checkpoint"),
        (["report", "--db", "{empty}", "--model", "{parent}"], "no labelled candidates in scope"),
        (["report", "--db", "{empty}", "--model", "{parent}", "--folds", "1"], "folds must be 0"),
        (["export", "--db", "{empty}", "--out", "{tmp}/x", "--crop-size", "16"], "go together"),
        (["export", "--db", "{empty}", "--out", "{tmp}/x", "--format", "cornell"], "no labelled candidates in DB"),
        (["export", "--db", "{empty}", "--out", "{tmp}/x", "--scene", "nope"], "no such scene id or scene file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, trained, capsys, argv, message):
    empty = labelled_db(tmp_path / "empty", scenes=1, label=False)
    empty.store.close()
    values = {"tmp": str(tmp_path), "empty": str(empty.path), "parent": str(trained[2])}
    capsys.readouterr()
    assert main([a.format(**values) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "m").exists() and not (tmp_path / "x").exists()


def test_the_recipe_and_label_flags_parse_into_their_configs():
    from annotator.labelled_data import LabelRule
    from annotator.retrain_recipe import RetrainRecipe, retrain_recipe

    argv = ["--db", "x.db", "--out", "o", "--epochs", "3", "--lr", "0.01", "--source", "robot", "--json"]
    args = cli.retrain.tyro.cli(cli.retrain.RetrainArgs, args=argv)
    assert args.recipe == RetrainRecipe(epochs=3, lr=0.01) and args.run.json
    assert args.labels.rule() == LabelRule(sources=("robot",))
    assert args.recipe.train_config(scratch=True) == retrain_recipe(True, epochs=3, lr=0.01)
    assert RetrainRecipe().train_config() == retrain_recipe()
