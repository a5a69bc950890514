"""``retrain --nproc 2``: DistributedDataParallel on the CPU (gloo), the same split and seed as one
process, one checkpoint written, the record saying how many processes trained it."""

from __future__ import annotations

import pytest

from annotator.retrain import RetrainConfig, retrain, retrain_recipe
from model.checkpoint import read_meta
from tests.annotator.labelled_db import labelled_db, tiny_checkpoint


@pytest.mark.slow
def test_two_processes_train_a_checkpoint_as_good_as_one(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=6, per_scene=24)
    parent = tiny_checkpoint(tmp_path / "parent")
    recipe = retrain_recipe(epochs=3, batch_size=16, threads=1)
    one = retrain(db.store, tmp_path / "one", parent, RetrainConfig(train=recipe, score_all=False))
    two = retrain(db.store, tmp_path / "two", parent, RetrainConfig(train=recipe, score_all=False, nproc=2))
    assert two.processes == 2 and one.processes == 1
    assert two.split["train"] == one.split["train"] and two.split["validation"] == one.split["validation"]
    assert len(two.history) == 3
    ap1, ap2 = one.metrics["average_precision"], two.metrics["average_precision"]
    assert abs(ap1 - ap2) <= 0.02, (ap1, ap2)
    record = read_meta(two.checkpoint)["training"]["retrain"]
    assert (
        record["processes"] == 2
        and record["validation_scenes"] == read_meta(one.checkpoint)["training"]["retrain"]["validation_scenes"]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db", "one", "parent", "two"]  # nothing else left
    assert {m.version for m in db.store.models()} >= {one.version, two.version}
