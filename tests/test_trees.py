"""Every example in trees/ stays alive: it parses, validates and is canonical."""

from __future__ import annotations

from pathlib import Path

import pytest

from kbt.comments import split_header, with_header
from kbt.format import format_tree
from kbt.parse import parse_tree, validate

TREES = sorted((Path(__file__).resolve().parent.parent / "trees").glob("*.bt"))


def test_the_examples_are_there():
    names = {p.name for p in TREES}
    assert {"paper_fig5.bt", "paper_fig5_simplified.bt", "forward.bt"} <= names
    assert len(names) >= 5


@pytest.mark.parametrize("path", TREES, ids=[p.name for p in TREES])
def test_example_parses_validates_and_is_canonical(path):
    text = path.read_text(encoding="utf-8")
    tree = parse_tree(text, str(path))
    assert validate(tree) == []
    header, inner = split_header(text)
    assert inner == [], "comments inside a tree are not canonical"
    assert with_header(header, format_tree(tree)) == text
