"""Finding synthetic scenes for the dataset command: a broken sidecar is one clear error."""

from __future__ import annotations

import pytest

from sim.dataset import find_synthetic_scenes
from sim.ground_truth import GT_SUFFIX
from store.errors import BinpickError


@pytest.mark.parametrize(
    ("text", "problem"), [("{not json", "cannot read ground truth"), ("[1, 2]", "not a JSON object")]
)
def test_a_broken_sidecar_is_named_in_one_error(tmp_path, text, problem):
    (tmp_path / "scene.tif").write_bytes(b"")
    sidecar = tmp_path / f"scene{GT_SUFFIX}"
    sidecar.write_text(text)
    with pytest.raises(BinpickError, match=problem) as error:
        find_synthetic_scenes(tmp_path)
    assert str(sidecar) in str(error.value)


def test_a_sidecar_names_its_scene_file(tmp_path):
    (tmp_path / "a.tif").write_bytes(b"")
    (tmp_path / f"a{GT_SUFFIX}").write_text('{"scene": "a.tif"}')
    (tmp_path / f"orphan{GT_SUFFIX}").write_text('{"scene": "missing.tif"}')
    assert find_synthetic_scenes(tmp_path) == [tmp_path / "a.tif"]
