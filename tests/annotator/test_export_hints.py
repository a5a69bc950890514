"""Export's refusal names the flag that counts the labels it found, and Cornell file names keep the
scene's hash apart from the suffix."""

from __future__ import annotations

import re

import numpy as np
import pytest

from annotator.export import ExportError, export_cornell, export_crops
from tests.annotator.labelled_db import TINY_CROP, labelled_db


def test_a_ground_truth_database_without_source_synthetic_suggests_the_flag(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=1, label=False)
    ids = db.candidates[0].ids
    db.store.append_labels(ids, np.full(len(ids), "feasible"), "ground-truth", source="synthetic")
    with pytest.raises(ExportError, match="its synthetic labels count with --source synthetic"):
        export_crops(db.store, tmp_path / "ex", TINY_CROP)


def test_cornell_file_names_separate_the_scene_hash_from_the_suffix(tmp_path):
    db = labelled_db(tmp_path / "db", scenes=1)
    result = export_cornell(db.store, tmp_path / "c")
    names = sorted(f["path"] for f in result.files)
    scene_id = db.candidates[0].scene_id
    assert len(names) == 2 and all(re.fullmatch(rf".+-{scene_id}_c(pos|neg)\.txt", n) for n in names), names
