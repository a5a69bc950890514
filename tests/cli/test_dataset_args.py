"""``binpick dataset`` parses the domain configs' own fields (issue 28: no CLI dataclass repeats
them): SamplerConfig's and LabelConfig's flagged fields only, GroundTruthCandidates whole."""

from __future__ import annotations

import dataclasses

import pytest

from cli.dataset import CONFIG_FLAGS, DatasetArgs, DatasetRun, parse_args
from model.sampling import SamplerConfig
from sim.dataset import GroundTruthCandidates
from sim.labels import LabelConfig
from store.errors import ConfigError

REQUIRED = ["--scenes", "s", "--out", "o"]


def test_the_flags_fill_the_configs_themselves():
    argv = [*REQUIRED, "--max-candidates", "300", "--seed", "3", "--approach-samples", "24", "--max-tilt-deg", "50",
            "--gt-candidates", "7", "--gt-in-stage1", "--workers", "2", "--limit", "1"]  # fmt: skip
    args = parse_args(argv)
    assert args.sampler == SamplerConfig(max_candidates=300, seed=3)
    assert args.labels == LabelConfig(approach_samples=24, max_tilt_deg=50.0)
    assert args.ground_truth == GroundTruthCandidates(gt_candidates=7, gt_in_stage1=True)
    assert args.run == DatasetRun(workers=2, limit=1)


def test_without_flags_the_configs_keep_their_defaults():
    args = parse_args(REQUIRED)
    assert (args.sampler, args.labels, args.ground_truth) == (SamplerConfig(), LabelConfig(), GroundTruthCandidates())


def test_no_field_is_repeated_and_the_other_config_fields_are_no_flags():
    groups = {"sampler", "labels", "ground_truth", "run"}  # flattened: their fields are the flags
    own = {f.name for f in dataclasses.fields(DatasetArgs)} - groups | {f.name for f in dataclasses.fields(DatasetRun)}
    assert groups <= {f.name for f in dataclasses.fields(DatasetArgs)}
    for config in (SamplerConfig, LabelConfig, GroundTruthCandidates):
        assert not own & {f.name for f in dataclasses.fields(config)}, config
    assert all(set(helps) <= {f.name for f in dataclasses.fields(cls)} for cls, helps in CONFIG_FLAGS.items())
    for flag in ("--edge-low-m", "--clearance-m", "--labels.clearance-m", "--sampler.seed"):
        with pytest.raises(SystemExit):
            parse_args([*REQUIRED, flag, "1"])


def test_the_configs_checks_are_the_flags_checks():
    with pytest.raises(ConfigError, match=r"labels: max_tilt_deg must be at most 90, got 100\.0"):
        parse_args([*REQUIRED, "--max-tilt-deg", "100"])
    with pytest.raises(ConfigError, match="sampler: max_candidates must be an integer >= 1, got 0"):
        parse_args([*REQUIRED, "--max-candidates", "0"])


def test_the_ground_truth_candidates_are_recorded_under_meta_jsons_keys():
    assert GroundTruthCandidates().to_dict() == {"gt_candidates": 300, "gt_in_stage1": False}
