"""The background retrain job: events folded into its state, a refusal in the child reported as one
line, and the per-epoch lines of training turned into events."""

from __future__ import annotations

import math

import pytest

from annotator.retrain import RetrainConfig, epoch_event, retrain_recipe
from annotator.retrain_job import JobState, RetrainJob
from tests.annotator.labelled_db import labelled_db, tiny_checkpoint


def test_the_training_line_of_an_epoch_becomes_an_event():
    line = "stage 1 epoch 3: train_loss=0.1234 average_precision=0.5000 roc_auc=nan accuracy_at_0_5=0.9000"
    event = epoch_event(line, epochs=10)
    assert event is not None
    assert event["kind"] == "epoch" and event["epoch"] == 3 and event["epochs"] == 10
    assert event["train_loss"] == pytest.approx(0.1234) and math.isnan(event["roc_auc"])
    assert epoch_event("box-0.png: 12 labelled crops", 10) is None
    assert epoch_event("stage 2 epoch 1: train_loss=1.0", 10) is None  # a retrain trains stage 1


def test_the_state_follows_the_events_to_the_end():
    state = JobState(epochs=2)
    state.apply({"kind": "phase", "phase": "crops"})
    state.apply({"kind": "crops", "scene": "a", "count": 12})
    state.apply({"kind": "phase", "phase": "train"})
    state.apply({"kind": "epoch", "epoch": 1, "epochs": 2, "train_loss": 0.5, "average_precision": 0.7})
    assert state.status == "running" and state.crops == 12 and state.fraction == 0.5 and not state.done
    assert state.history == [{"epoch": 1, "train_loss": 0.5, "average_precision": 0.7}]
    state.apply({"kind": "finished", "result": {"version": "m"}})
    assert state.done and state.fraction == 1.0 and state.ended is not None


@pytest.mark.slow
def test_a_refusal_in_the_retrain_process_comes_back_as_one_line(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=1)  # one labelled scene: none can be held out
    config = RetrainConfig(train=retrain_recipe(epochs=1, batch_size=16), score_all=False)
    job = RetrainJob(db.path, tmp_path / "models" / "m1", tiny_checkpoint(tmp_path / "p"), config).start()
    state = job.wait(120)
    assert state.status == "failed"
    assert "at least 2 labelled scenes" in state.message and "\n" not in state.message
    assert not (tmp_path / "models").exists()
    assert job.config.train.threads == 1  # the job's default: one torch thread
