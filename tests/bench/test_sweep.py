"""bench.sweep over several datasets: one row per dataset at its own crop configuration and channels."""

from __future__ import annotations

import numpy as np

from bench.sweep import DATASET_COLUMNS, _finish, sweep_datasets
from model.crops import CropConfig
from model.data import CropSet
from tests.model.synthetic_crops import synthetic_crops, write_dataset

GRIPPER = {"name": "test-jaw", "opening_max_m": 0.06}


def test_each_dataset_is_trained_at_its_own_crop_configuration(tmp_path, capsys):
    one = synthetic_crops(n=64, size=16)
    two = CropSet(np.concatenate([one.crops, np.ones_like(one.crops)], axis=1), one.scene, one.part, one.label,
                  one.target_uv)  # fmt: skip
    write_dataset(tmp_path / "v1", one, CropConfig(size_px=16, extent=0.09).to_dict(), GRIPPER)
    write_dataset(tmp_path / "v2", two, CropConfig.version2(16, 0.12).to_dict(), GRIPPER)
    rows = sweep_datasets([tmp_path / "v1", tmp_path / "v2"], epochs=1, max_minutes=None)
    assert [(r["encoding"], r["extent"], r["epochs"]) for r in rows] == [
        ("height", 0.09, 1),
        ("height+validity", 0.12, 1),
    ]
    assert all(0.0 <= r["val_ap"] <= 1.0 and r["score_crops_per_s"] > 0 for r in rows)
    for r in rows:
        r["data_name"] = r["data"].rsplit("/", 1)[-1]
    _finish(rows, DATASET_COLUMNS, tmp_path / "sweep.json")
    table = capsys.readouterr().out.strip().splitlines()[-4:]  # header, rule, two rows
    assert table[0].startswith("| data | crop | extent (m)") and table[3].startswith(
        "| v2 | 16 | 0.12 | height+validity"
    )
    assert (tmp_path / "sweep.json").is_file()
