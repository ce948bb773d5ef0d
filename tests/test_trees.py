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


@pytest.mark.parametrize("path", TREES, ids=[p.name for p in TREES])
def test_example_simplifies_sizes_compiles_and_simulates(path):
    """Every example goes through every command's library call."""
    from kbt.compile import c_header
    from kbt.encode import encode
    from kbt.nodes import tree_bytes, walk
    from kbt.sim import World, simulate
    from kbt.simplify import simplify
    from kbt.size import size_report

    tree = parse_tree(path.read_text(encoding="utf-8"), str(path))
    simple = simplify(tree)
    assert validate(simple) == [] and tree_bytes(simple) <= tree_bytes(tree)
    report = size_report(tree, str(path))
    # Against oracles other than the resource model itself: the encoder's image,
    # the tree's own shape, and the paper's equation 4.
    r = report.resources
    assert report.ok and r.tr_size == len(encode(tree)) and r.nodes == len(list(walk(tree)))
    assert r.depth == _depth(tree) and r.tr_stack == 16 * r.depth
    assert r.r_usage == max(r.tr_size / 1024, r.tr_stack / 500) and r.k == 1.0
    header = c_header(tree, str(path))
    assert f"{tree_bytes(tree)}u" in header
    (run,) = simulate(tree, World(test_length=20, batch=1), seed=1, runs=[0])
    assert 0 <= run.food <= run.pickups and run.fitness >= 0


def _depth(node) -> int:
    return 1 + max((_depth(c) for c in node.children), default=0)
