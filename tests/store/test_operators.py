"""The one operator-name rule (store.operators), and that every writer applies it."""

from __future__ import annotations

import json

import pytest

from store.db import LabelStore
from store.db.errors import ImportFormatError, LabelError
from store.errors import ConfigError
from store.operators import check_operator, operator_problem
from tests.store.db_helpers import seeded

HTML_NAME = '<img src=x onerror="alert(1)">'


def test_names_are_stripped_and_checked():
    assert check_operator("  Ana B. ") == "Ana B."
    assert check_operator("cara@cell-2_x") == "cara@cell-2_x"
    assert check_operator("Zoë") == "Zoë"
    for bad in ("", "   ", "a;drop", "x" * 65, HTML_NAME, "a\nb", "[x](javascript:1)", 7):
        with pytest.raises(ConfigError):
            check_operator(bad)


def test_reserved_names_belong_to_their_source():
    for name in ("robot", "Robot", "ground-truth", " GROUND-TRUTH "):
        assert operator_problem(name, "human") is not None
        assert operator_problem(name, "import") is not None
    assert operator_problem("robot", "robot") is None
    assert operator_problem("ground-truth", "synthetic") is None
    assert operator_problem("robot", "synthetic") is not None


@pytest.fixture
def store(tmp_path):
    with LabelStore.open(tmp_path / "labels.db") as s:
        yield s


def test_the_store_refuses_what_the_rule_refuses(store):
    ids = seeded(store)[0].ids
    with pytest.raises(LabelError, match="operator"):
        store.append_label(int(ids[0]), "feasible", HTML_NAME)
    with pytest.raises(LabelError, match="reserved"):
        store.append_label(int(ids[0]), "feasible", "robot", source="human")
    store.append_label(int(ids[0]), "feasible", "robot", source="robot")
    assert [e.operator for e in store.events()] == ["robot"]


def test_import_labels_applies_the_same_rule(store, tmp_path):
    ids = seeded(store)[0].ids
    path = tmp_path / "labels.jsonl"
    line = {"candidate": f"{int(ids[0]) & 0xFFFFFFFFFFFFFFFF:016x}", "label": "feasible", "operator": HTML_NAME}
    path.write_text(json.dumps(line) + "\n")
    with pytest.raises(ImportFormatError, match=r"labels.jsonl:1: operator"):
        store.import_labels(path)
    line["operator"] = "ground-truth"
    path.write_text(json.dumps(line) + "\n")
    with pytest.raises(ImportFormatError, match="reserved"):
        store.import_labels(path)
    assert store.events() == []
