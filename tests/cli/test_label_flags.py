"""The label-rule flags default to the label rule's defaults and parse into it."""

from __future__ import annotations

from annotator.labelled_data import LabelRule
from cli.label_flags import LabelRuleFlags


def test_the_flags_default_to_the_rule_and_make_it():
    assert LabelRuleFlags().rule() == LabelRule()
    assert LabelRuleFlags(("robot",), "majority").rule() == LabelRule(sources=("robot",), disagreements="majority")
