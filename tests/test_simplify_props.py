"""kbt simplify's guarantee, checked against the reference interpreter.

For random trees (every node kind, depths up to the kilobot's 31, trees
with `set`) and random traces of 200 ticks: the simplified tree gives the
same root status, motors and send_signal on every tick as the original,
with the draws fed per probm node (keyed by `Prob.tag`).  Also idempotence,
never larger in bytes or depth, and every rule alone being exact.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from test_simplify_support import random_case, random_trace, same_behaviour

from kbt.format import format_tree
from kbt.nodes import (
    Compare,
    Decorator,
    Fixed,
    Move,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    depth,
    read_entries,
    tree_bytes,
    walk,
    written_entries,
)
from kbt.parse import parse_tree, validate
from kbt.simplify import RANGE_RULES, RULES, explain, simplify

TICKS = 200
RULE_CASES, RULE_SEEDS = 40, 6000  # rewrites checked per rule, and the seeds allowed to find them


def check_case(seed: int, assume_ranges: bool = False):
    tree = random_case(seed)
    result = explain(tree, assume_ranges)
    out = result.tree
    inputs, draws = random_trace(tree, TICKS, np.random.default_rng(seed), ranges=assume_ranges)
    diff = same_behaviour(tree, out, inputs, draws)
    assert diff is None, f"seed {seed}: {diff}\n{format_tree(tree, True)}{format_tree(out, True)}"
    assert simplify(out, assume_ranges) == out, f"seed {seed}: not idempotent"
    assert tree_bytes(out) <= tree_bytes(tree) and depth(out) <= depth(tree), f"seed {seed}: grew"
    assert validate(out) == [], f"seed {seed}: invalid result"
    assert parse_tree(format_tree(out)) == out
    return tree, result


def _corpus_stats(seeds, assume_ranges=False):
    fired, kinds, changed, deepest, with_sets, read_and_set = Counter(), set(), 0, 0, 0, 0
    for seed in seeds:
        tree, result = check_case(seed, assume_ranges)
        fired.update(r.rule for r in result.rewrites)
        kinds.update(type(n) for n in walk(tree))
        changed += result.tree != tree
        deepest = max(deepest, depth(tree))
        with_sets += any(isinstance(n, Set) for n in walk(tree))
        read_and_set += bool(read_entries(tree) & written_entries(tree))
    return fired, kinds, changed, deepest, with_sets, read_and_set


def test_simplified_trees_behave_exactly_like_the_originals():
    seeds = range(3000)
    fired, kinds, changed, deepest, with_sets, read_and_set = _corpus_stats(seeds)
    # The corpus is not vacuous: every node kind, the kilobot's depth, sets,
    # most trees rewritten, and every exact rule used many times.
    assert kinds == {Seq, Sel, Prob, Repeat, Decorator, Fixed, Move, Compare, Set}
    assert deepest == 31
    assert with_sets > len(seeds) // 2
    assert read_and_set > len(seeds) // 10  # scratchpad/send_signal both written and compared
    assert changed > len(seeds) // 3
    for rule in RULES:
        assert fired[rule.name] >= 10, (rule.name, fired)
    assert fired["size_guard"] > 0


def test_assumed_ranges_are_exact_for_inputs_in_range():
    fired, *_ = _corpus_stats(range(6000, 7200), assume_ranges=True)
    assert fired["assumed_ranges"] > 100


@pytest.mark.parametrize("rule", RULES + RANGE_RULES, ids=lambda r: r.name)
def test_each_rule_alone_is_exact_and_returns_its_input_when_it_does_not_apply(rule):
    # Each rule is checked on as many trees it rewrites (RULE_CASES), however
    # rarely it applies: a fixed number of seeds left the rare rules (known
    # conditions: 9 rewrites in 150 trees) almost untested.
    applied, seed = 0, 20_000
    while applied < RULE_CASES and seed < 20_000 + RULE_SEEDS:
        tree = random_case(seed)
        out = rule(tree)
        seed += 1
        if out == tree:
            assert out is tree  # unchanged means the very same object
            continue
        applied += 1
        assert validate(out) == [], format_tree(out, True)
        inputs, draws = random_trace(tree, TICKS, np.random.default_rng(seed), ranges=rule.assume_ranges)
        diff = same_behaviour(tree, out, inputs, draws)
        assert diff is None, f"{rule.name}, seed {seed - 1}: {diff}"
    assert applied == RULE_CASES, f"{rule.name} applied to only {applied} of {seed - 20_000} trees"


def test_probm_tags_survive_so_draws_stay_per_node():
    # The first probm can only choose mf(): it goes.  The second keeps tag 1,
    # so it reads the same stream it read before -- nothing shifts.
    tree = parse_tree("seqm2(probm2(1.5, mf(), ml()), probm2(0.5, ml(), mr()))")
    out = simplify(tree)
    assert out == parse_tree("seqm2(mf(), probm2(0.5, ml(), mr()))")
    assert [n.tag for n in walk(out) if isinstance(n, Prob)] == [1]
    inputs = np.zeros((50, 7), np.float32)
    draws = np.random.default_rng(1).random((50, 2))
    assert same_behaviour(tree, out, inputs, draws) is None


def test_untagged_probms_get_the_interpreters_preorder_keys():
    tree = Seq((Prob((1.5,), (Move(3), Move(1))), Prob((0.5,), (Move(1), Move(2)))))
    out = simplify(tree)
    assert [n.tag for n in walk(out) if isinstance(n, Prob)] == [1]
    draws = np.random.default_rng(2).random((50, 2))
    assert same_behaviour(tree, out, np.zeros((50, 7), np.float32), draws) is None


@pytest.mark.slow
def test_many_more_random_trees():
    _corpus_stats(range(100_000, 160_000))
    _corpus_stats(range(200_000, 220_000), assume_ranges=True)
