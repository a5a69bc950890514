"""``binpick synth``'s flags: the same as always, parsed straight into HeapConfig and ViewConfig."""

from __future__ import annotations

import re

import pytest
import tyro

from cli.main import main as binpick
from cli.synth import SynthArgs
from sim.heap import HeapConfig
from sim.synth import ViewConfig

#: every flag of ``binpick synth --help`` before the CLI parsed the domain configs directly (1145273)
FLAGS = (
    "--base-rise-m --bin-length-m --bin-width-m --camera --count-max --count-min --distance-m --help --json"
    " --no-json --no-quiet --no-resume --out --part --quiet --resume --scenes --seed --start-index"
    " --telecentric-pixel-m --tilt-max-deg --units --workers"
).split()


def test_the_flags_are_those_the_command_always_had(capsys):
    with pytest.raises(SystemExit):
        binpick(["synth", "--help"])
    text = capsys.readouterr().out
    assert sorted(set(re.findall(r"(?<![\w-])--[a-z][a-z.-]*[a-z]", text))) == FLAGS


def test_the_heap_and_view_flags_are_the_configs_themselves():
    args = tyro.cli(SynthArgs, args=["--out", "x"])
    assert args.heap == HeapConfig() and args.view == ViewConfig() and args.bin.bin_length_m is None
    argv = ["--out", "x", "--count-min", "3", "--count-max", "4", "--distance-m", "0.8", "--tilt-max-deg", "2",
            "--bin-width-m", "0.25", "--json"]  # fmt: skip
    args = tyro.cli(SynthArgs, args=argv)
    assert args.heap == HeapConfig(count_min=3, count_max=4) and args.view == ViewConfig(distance_m=0.8, tilt_max_deg=2)
    assert args.bin.bin_width_m == 0.25 and args.output.json and not args.output.resume
