"""The dataset shard format has one owner (:mod:`model.shards`): what ``binpick dataset`` and
``binpick export`` write through :class:`ShardWriter` reads back array for array, as the plain
``np.savez`` shards of earlier versions (and of :func:`tests.model.synthetic_crops.write_dataset`) do."""

from __future__ import annotations

import numpy as np
import pytest

import annotator.export
import sim.dataset
from model.data import load_stage
from model.shards import REQUIRED, ShardWriter, read_stage, shard_index, shard_path
from tests.model.synthetic_crops import synthetic_crops


def _columns(n: int, seed: int, stage: int) -> dict[str, np.ndarray]:
    data = synthetic_crops(n=n, size=16, seed=seed)
    cols = {"crops": data.crops, "scene": data.scene.astype("<U64"), "part": data.part.astype("<U32")}
    assert data.label is not None and data.target_uv is not None
    if stage == 1:
        cols["label"] = data.label
    else:
        cols["target_uv"] = data.target_uv.astype(np.float32)
    cols["candidate_id"] = np.arange(n, dtype=np.int64) + 1000 * seed  # a writer's own column
    return cols


def test_both_writers_use_the_one_shard_writer():
    assert sim.dataset.ShardWriter is ShardWriter and annotator.export.ShardWriter is ShardWriter


@pytest.mark.parametrize("compress", [False, True])
@pytest.mark.parametrize("stage", [1, 2])
def test_shards_written_by_the_writer_read_back_array_for_array(tmp_path, stage, compress):
    parts = [_columns(n, seed, stage) for seed, n in enumerate((7, 0, 12, 5))]
    writer = ShardWriter(tmp_path / "new" / f"stage{stage}", shard_size=10, compress=compress)
    for cols in parts:
        writer.add(cols)
    files = writer.close()
    assert [rows for _, rows in files] == [10, 10, 4] and writer.total == 24
    assert [shard_index(path) for path, _ in files] == [0, 1, 2]
    every = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    if stage == 1:
        assert writer.positives == int(every["label"].sum())
    got = read_stage(tmp_path / "new", stage)
    assert list(got) == list(REQUIRED[stage])
    for key in REQUIRED[stage]:
        assert got[key].dtype == every[key].dtype and np.array_equal(got[key], every[key]), key
    with np.load(files[1][0]) as z:  # the writer's own columns are kept in the file
        np.testing.assert_array_equal(z["candidate_id"], every["candidate_id"][10:20])

    old = tmp_path / "old" / f"stage{stage}"  # the plain np.savez shards the format began with
    old.mkdir(parents=True)
    for index, start in enumerate((0, 10, 20)):
        np.savez(shard_path(old, index), **{k: v[start : start + 10] for k, v in every.items()})  # pyright: ignore[reportArgumentType]
    before, after = load_stage(tmp_path / "old", stage), load_stage(tmp_path / "new", stage)
    for key in ("crops", "scene", "part", "label", "target_uv"):
        a, b = getattr(before, key), getattr(after, key)
        assert (a is None and b is None) or (a is not None and b is not None and a.dtype == b.dtype), key
        assert a is None or np.array_equal(a, np.asarray(b)), key
