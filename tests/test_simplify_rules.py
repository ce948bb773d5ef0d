"""Golden before/after pairs, one folder per rule (tests/fixtures/simplify/).

`<rule>/<case>.before.bt` run through that one rule gives `<case>.after.bt`
(an `all/` case runs the whole simplifier).  Adding a case is adding two
text files.  Each pair is also checked to behave alike on random traces, so
a wrong golden file cannot slip in.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_simplify_support import random_trace, same_behaviour

from kbt.comments import split_header
from kbt.format import format_tree
from kbt.parse import parse_tree
from kbt.simplify import RANGE_RULES, RULES, simplify

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "simplify"
BY_NAME = {r.name: r for r in RULES + RANGE_RULES}
CASES = sorted(FIXTURES.glob("*/*.before.bt"))


def _tree_text(path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    header, _ = split_header(text)
    return text[len(header):].lstrip("\n") if header else text


def test_every_rule_has_golden_cases_including_one_it_leaves_alone():
    folders = {p.parent.name for p in CASES}
    assert folders == set(BY_NAME) | {"all"}
    for name in BY_NAME:
        outcomes = [_tree_text(p) == _tree_text(p.with_name(p.name.replace(".before", ".after")))
                    for p in CASES if p.parent.name == name]
        assert False in outcomes, f"{name}: no case it rewrites"
        assert True in outcomes, f"{name}: no case it must leave alone"


def _run(before: Path):
    rule = before.parent.name
    tree = parse_tree(before.read_text(encoding="utf-8"), str(before))
    ranges = rule != "all" and BY_NAME[rule].assume_ranges
    return tree, (simplify(tree) if rule == "all" else BY_NAME[rule](tree)), ranges


_IDS = {"ids": lambda p: f"{p.parent.name}/{p.name.split('.')[0]}"}


@pytest.mark.parametrize("before", CASES, **_IDS)
def test_golden(before: Path):
    after = before.with_name(before.name.replace(".before", ".after"))
    tree, out, _ = _run(before)
    expected = _tree_text(after)
    assert format_tree(parse_tree(expected)) == expected, f"{after.name} is not in canonical form"
    assert format_tree(out) == expected
    if out == tree and before.parent.name != "all":
        assert out is tree  # a rule that does not apply returns its input


@pytest.mark.parametrize("before", CASES, **_IDS)
def test_golden_pairs_behave_alike(before: Path):
    # The pair itself, so a wrong golden file cannot slip in.
    tree, _, ranges = _run(before)
    out = parse_tree(_tree_text(before.with_name(before.name.replace(".before", ".after"))))
    for seed in range(20):
        inputs, draws = random_trace(tree, 100, np.random.default_rng(seed), ranges=ranges)
        assert same_behaviour(tree, out, inputs, draws) is None
