from __future__ import annotations

import pytest

from annotator.hotkeys import Hotkeys
from store.errors import ConfigError, NotFoundError


def test_defaults_are_the_documented_keys():
    assert Hotkeys().actions() == {
        "feasible": "F",
        "infeasible": "X",
        "skip": "S",
        "undo": "Z",
        "next": "N",
        "previous": "P",
        "help": "H",
        "centre": "C",
    }


def test_a_file_remaps_some_keys_and_keeps_the_rest(tmp_path):
    path = tmp_path / "keys.toml"
    path.write_text('[hotkeys]\nfeasible = "j"\ninfeasible = "k"\nnext = "ArrowRight"\n')
    keys = Hotkeys.load(path)
    assert (keys.feasible, keys.infeasible, keys.next, keys.skip) == ("J", "K", "arrowright", "S")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[hotkeys]\nfeasible = "X"\n', "infeasible and feasible are both bound to 'X'|feasible and infeasible"),
        ('[hotkeys]\nlike = "L"\n', "unknown hotkey action"),
        ('[hotkeys]\nskip = "F1"\n', "skip = 'f1' is not a key"),
        ("[hotkeys]\nskip = 3\n", "must be a string"),
        ("[hotkeys\n", "not valid TOML"),
    ],
)
def test_bad_files_name_the_problem(tmp_path, text, message):
    path = tmp_path / "keys.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        Hotkeys.load(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(NotFoundError, match="cannot read hotkey file"):
        Hotkeys.load(tmp_path / "nope.toml")
