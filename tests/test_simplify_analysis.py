"""The simplifier's analysis and engine helpers, against independent oracles.

Every rule trusts kbt/simplify/analysis.py, so its answers are checked on
their own: statuses and effects against the reference interpreter ticking
the subtree from many blackboards, decided comparisons against every
combination of the values their operands can hold, probm reachability
against `kbt.interp.choose` at every edge of the running sums.  Also a quick,
fixed sample of the behaviour guarantee (tests/test_simplify_props.py runs
thousands of trees; this runs in about a second, so mutation testing can
use it), each rule alone included.
"""

from __future__ import annotations

import itertools
import math
import random

import numpy as np
import pytest
from test_simplify_support import random_case, random_trace, same_behaviour

from kbt.format import format_tree
from kbt.interp import Interpreter, choose
from kbt.nodes import (
    MOTORS,
    N_ENTRIES,
    WRITABLE,
    Compare,
    Const,
    Entry,
    Fixed,
    Move,
    Prob,
    Sel,
    Seq,
    Set,
    Status,
    depth,
    f32,
    tree_bytes,
    walk,
)
from kbt.parse import parse_tree, validate
from kbt.randtree import random_tree
from kbt.simplify import RANGE_RULES, RULES, explain, rules, simplify
from kbt.simplify.analysis import (
    ASSUMED_RANGES,
    BIT,
    Analysis,
    F,
    R,
    S,
    assumption_text,
    cumulative,
    describe,
    reachable_children,
    status_text,
)
from kbt.simplify.engine import Origin, collapse_note, origin_at, origin_of, rebuild, remap
from kbt.simplify.static_compares import assumed_ranges, static_compares

# ------------------------------------------------------------ node summaries


def _node_in(tree_text: str, path: tuple[int, ...]):
    tree = parse_tree(tree_text)
    node = tree
    for i in path:
        node = node.children[i]
    return Analysis(tree), node


# (tree, path of the node, can, effect, writes, draws): worked out by hand from REFERENCE section 1.
INFO_TABLE = [
    ("successl()", (), S, False, set(), False),
    ("failurel()", (), F, False, set(), False),
    ("mf()", (), S | R, True, set(), False),
    ("ifgecon(density, 0.5)", (), S | F, False, set(), False),
    ("seqm2(set(scratchpad, 1.0), ifgecon(scratchpad, 0.5))", (0,), S, True, {1}, False),
    ("seqm2(set(scratchpad, 1.0), mf())", (0,), S, False, {1}, False),  # scratchpad is never read
    ("seqm2(set(send_signal, 1.0), mf())", (0,), S, True, {2}, False),  # the robot reads send_signal
    ("seqm2(set(send_signal, 0.0), mf())", (0,), S, False, {2}, False),  # only ever 0
    ("seqm2(ifgecon(density, 0.5), mf())", (), S | F | R, True, set(), False),
    ("seqm2(failurel(), set(send_signal, 1.0))", (), F, False, set(), False),  # the set is never reached
    ("seqm3(mf(), set(send_signal, 1.0), failurel())", (), F | R, True, {2}, False),
    ("selm2(successl(), probm2(0.5, mf(), ml()))", (), S, False, set(), False),
    ("selm2(ifgecon(density, 0.5), mf())", (), S | R, True, set(), False),
    ("selm2(failurel(), failurel())", (), F, False, set(), False),
    ("probm2(0.5, mf(), failurel())", (), S | F | R, True, set(), True),
    ("probm2(1.5, ifgecon(density, 0.5), mf())", (), S | F, False, set(), True),  # mf() never chosen
    ("probm2(0.0, mf(), set(send_signal, 2.0))", (), S, True, {2}, True),  # mf() never chosen
    ("repeat(1, mf())", (), S | R, True, set(), False),
    ("repeat(3, ifgecon(density, 0.5))", (), S | F | R, False, set(), False),
    ("repeat(2, failurel())", (), F, False, set(), False),
    ("repeat(2, successl())", (), S | R, False, set(), False),
    ("repeat(2, probm2(0.5, successl(), failurel()))", (), S | F | R, False, set(), True),
    ("successd(ifgecon(density, 0.5))", (), S, False, set(), False),
    ("successd(mf())", (), S | R, True, set(), False),
    ("failured(successl())", (), F, False, set(), False),
    ("successd(failurel())", (), S, False, set(), False),
    ("failured(seqm2(mf(), set(send_signal, 1.0)))", (), F | R, True, {2}, False),
    ("successd(probm2(0.5, set(scratchpad, 1.0), ifgecon(scratchpad, 1.0)))", (), S, True, {1}, True),
]


@pytest.mark.parametrize("text, path, can, effect, writes, draws", INFO_TABLE)
def test_info_by_hand(text, path, can, effect, writes, draws):
    an, node = _node_in(text, path)
    info = an.info(node)
    assert (info.can, info.effect, set(info.writes), info.draws) == (can, effect, writes, draws)
    assert info.pure == (not effect and not can & R)
    assert an.info(node) is info  # memoised


def _tick_alone(node, an: Analysis, rng: random.Random, ticks: int = 4):
    """Tick `node` as a tree of its own from blackboards its context allows
    (writable entries hold values some set writes; motors already set or not,
    as after an earlier move in the tick); what was seen."""
    interp = Interpreter(node)
    seen, moved, wrote, drew = set(), False, set(), False
    bb = [0.0] * N_ENTRIES
    for w in WRITABLE:
        bb[w] = rng.choice(sorted(an.values[w]))
    for _ in range(ticks):
        bb[3:] = [f32(rng.choice((0.0, 1.0, -1.0, 0.5, 0.25, 2.0, rng.uniform(-2, 2)))) for _ in range(7)]
        bb[MOTORS] = rng.choice((0.0, 0.0, 1.0))
        before = list(bb)

        def draw(key):
            nonlocal drew
            drew = True
            return rng.choice((0.0, 0.5, 0.999, rng.random()))

        seen.add(interp._tick(0, bb, draw))
        moved |= bb[MOTORS] != before[MOTORS]
        wrote |= {w for w in WRITABLE if bb[w] != before[w]}
    return seen, moved, wrote, drew


def test_info_is_sound_against_the_interpreter():
    # Over every node of random trees: what the interpreter does is within what
    # the analysis allows.  (The table above checks that it is also sharp.)
    rng = random.Random(5)
    checked = 0
    for seed in range(40):
        tree = random_tree(random.Random(seed), 4, 3, 0.35)
        an = Analysis(tree)
        for node in walk(tree):
            info = an.info(node)
            for _ in range(6):
                seen, moved, wrote, drew = _tick_alone(node, an, rng)
                assert not any(BIT[s] & ~info.can for s in seen), (format_tree(node, True), seen, info)
                assert not moved or info.effect, format_tree(node, True)
                assert wrote <= info.writes, format_tree(node, True)
                assert not drew or info.draws, format_tree(node, True)
                checked += 1
    assert checked > 1000


def test_reachable_count():
    cases = [
        ("seqm3(ifgecon(density, 0.5), failurel(), mf())", 2),
        ("seqm3(mf(), ml(), mr())", 3),
        ("seqm2(failurel(), mf())", 1),
        ("selm3(failurel(), successl(), mf())", 2),
        ("selm3(mf(), ml(), mr())", 1),
        ("selm2(ifgecon(density, 0.5), mf())", 2),
    ]
    for text, k in cases:
        tree = parse_tree(text)
        assert Analysis(tree).reachable_count(tree) == k, text


# ------------------------------------------------------------------ entries


def test_entry_facts():
    tree = parse_tree("seqm4(set(scratchpad, 1.0), set(scratchpad, 0.5), ifltvar(scratchpad, density), "
                      "set(send_signal, 0.0))")
    an = Analysis(tree)
    assert an.read == {1, 6}
    assert an.written == {1, 2}
    assert an.values == {1: {0.0, 0.5, 1.0}, 2: {0.0}}
    assert an.constant_value(2) == 0.0
    assert an.constant_value(1) is None and an.constant_value(6) is None and an.constant_value(0) is None
    assert an.bounds(Entry(1)) == (0.0, 1.0)
    assert an.bounds(Const(-2.5)) == (-2.5, -2.5)
    assert an.bounds(Entry(6)) == (-math.inf, math.inf)
    assert an.bounds(Entry(6), ranges=True) == (0.0, math.inf)
    assert an.bounds(Entry(4), ranges=True) == (0.0, 1.0)
    assert an.bounds(Entry(8), ranges=True) == (-math.inf, math.inf)
    assert an.bounds(Entry(1), ranges=True) == (0.0, 1.0)  # written entries keep their values
    assert an.value_text(1) == "0.0 and 0.5 and 1.0"
    assert an.value_text(2) == "0.0"


def test_value_text_shortens_after_three_values():
    an = Analysis(parse_tree("seqm4(set(scratchpad, 2.0), set(scratchpad, -1.0), set(scratchpad, 0.5), mf())"))
    assert an.value_text(1) == "-1.0, 0.0, 0.5, ..."
    an = Analysis(parse_tree("seqm3(set(scratchpad, 2.0), set(scratchpad, -1.0), mf())"))
    assert an.value_text(1) == "-1.0 and 0.0 and 2.0"


@pytest.mark.parametrize("text, observable", [
    ("seqm2(set(scratchpad, 1.0), ifgecon(scratchpad, 0.5))", True),
    ("seqm2(set(scratchpad, 1.0), ifgecon(density, 0.5))", False),  # never read
    ("seqm2(set(scratchpad, 0.0), ifgecon(scratchpad, 0.5))", False),  # only ever 0
    ("seqm2(set(send_signal, 1.0), mf())", True),  # the robot reads it
    ("seqm2(set(send_signal, 0.0), mf())", False),
    ("seqm3(set(send_signal, 0.0), set(send_signal, 1.0), mf())", True),  # 0 after 1 changes it
    ("seqm2(set(scratchpad, 1.0), ifgecon(scratchpad, 1.0))", True),
])
def test_set_observable(text, observable):
    tree = parse_tree(text)
    assert Analysis(tree).set_observable(tree.children[0]) is observable


# Sample values of a sensor: ties with every constant around, and far out.
def _sensor_values(entry: int, consts: list[float], ranges: bool) -> list[float]:
    if ranges and entry in ASSUMED_RANGES:
        lo, hi = ASSUMED_RANGES[entry]
        if hi == 1.0:
            return [0.0, 1.0]
        pool = [0.0, 1e-30, 0.5, 1.0, 3e38]
    else:
        pool = [-3e38, -1.0, 0.0, 1.0, 3e38]
    for c in consts:
        c32 = np.float32(c)
        pool += [c, float(np.nextafter(c32, np.float32(-np.inf))), float(np.nextafter(c32, np.float32(np.inf)))]
    lo = 0.0 if ranges and entry in ASSUMED_RANGES else -math.inf
    return sorted({v for v in pool if v >= lo})


def _brute_decide(node: Compare, an: Analysis, ranges: bool) -> bool | None:
    consts = [o.value for o in (node.left, node.right) if isinstance(o, Const)]
    consts += [v for o in (node.left, node.right) if isinstance(o, Entry) and o.index in an.values
               for v in an.values[o.index]]

    def values(o):
        if isinstance(o, Const):
            return [o.value]
        if o.index in an.values:
            return sorted(an.values[o.index])
        return _sensor_values(o.index, consts, ranges)

    results = set()
    for x, y in itertools.product(values(node.left), values(node.right)):
        if node.left == node.right:
            y = x
        results.add(x < y if node.op == "lt" else x >= y)
    return results.pop() if len(results) == 1 else None


def _compare_cases():
    rng = random.Random(11)
    consts = (0.0, 1.0, -1.0, 0.5, 2.0, -0.0, 1e-30)
    for _ in range(400):
        sets = [Set(rng.choice(WRITABLE), rng.choice(consts)) for _ in range(rng.randint(0, 3))]
        ops = [Entry(rng.randint(1, 9)) if rng.random() < 0.7 else Const(rng.choice(consts)) for _ in range(2)]
        if isinstance(ops[0], Const) and isinstance(ops[1], Const):
            ops[0] = Entry(rng.choice((1, 2, 4, 6)))
        if rng.random() < 0.1:
            ops[1] = ops[0]
        node = Compare(rng.choice(("lt", "ge")), *ops)
        yield Seq((*sets, node, Move(3))) if sets else Seq((node, Move(3))), node


@pytest.mark.parametrize("ranges", [False, True])
def test_decide_is_exact_against_every_operand_value(ranges):
    # Operands are independent (or the same entry), so the interval test is not
    # only sound but exact: it decides whenever every combination agrees.
    decided = 0
    for tree, node in _compare_cases():
        an = Analysis(tree)
        got = an.decide(node, ranges)
        assert got == _brute_decide(node, an, ranges), (format_tree(tree, True), ranges)
        decided += got is not None
    assert decided > 60


def test_assumption_text():
    assert assumption_text(3) == "received_signal is 0 or 1"
    assert assumption_text(4) == "detected_food is 0 or 1"
    assert assumption_text(5) == "carrying_food is 0 or 1"
    assert assumption_text(6) == "density >= 0"


def test_status_text_and_describe():
    assert status_text(S) == "succeeds" and status_text(F) == "fails"
    short = parse_tree("seqm2(ifgecon(density, 0.5), mf())")
    assert describe(short) == "seqm2(ifgecon(density, 0.5), mf())"
    long = parse_tree("seqm3(ifgecon(density, 0.5), ifltcon(delta_density, 0.25), mf())")
    text = format_tree(long, compact=True).rstrip("\n")
    assert len(text) > 60 and describe(long) == "seqm3(...)"
    assert describe(long, limit=len(text)) == text
    assert describe(long, limit=len(text) - 1) == "seqm3(...)"
    assert describe(Move(3), limit=3) == "mf(...)"  # (never that short in a message)


# ------------------------------------------------------------------- probm


PROBS = [
    (0.5,), (1.0,), (1.5,), (0.0,), (0.5, 0.5), (0.5, 0.6), (1.0, 0.0), (0.0, 0.0, 1.0), (0.25, 0.0, 0.75),
    (0.5, 1e-9, 0.5), (0.3, 0.3, 0.3, 0.3), (1.0, 1.0), (2.0, 0.0), (0.1, 0.2, 0.3, 0.4), (1e-9,),
    (0.999999, 1e-6, 0.5), (3e38, 3e38), (0.0,) * 5,
]


def _reachable_by_choose(probs) -> list[bool]:
    # choose is a step function of r32 with steps at the running sums, so r32 in
    # {0, 1, each sum and its float neighbours} meets every child's interval.
    acc = np.add.accumulate(np.array(probs, dtype=np.float32))
    points = {np.float32(0.0), np.float32(1.0)}
    for a in acc:
        points |= {a, np.nextafter(a, np.float32(-np.inf)), np.nextafter(a, np.float32(np.inf))}
    hit = {choose(probs, float(r)) for r in points if 0.0 <= r <= 1.0}
    return [i in hit for i in range(len(probs) + 1)]


@pytest.mark.parametrize("probs", PROBS, ids=str)
def test_reachable_children_is_chooses(probs):
    with np.errstate(over="ignore"):
        assert reachable_children(probs) == _reachable_by_choose(probs)
        assert cumulative(probs) == list(np.add.accumulate(np.array(probs, dtype=np.float32)))
        assert all(type(a) is np.float32 for a in cumulative(probs))


def test_reachable_children_on_random_probabilities():
    rng = random.Random(3)
    for _ in range(300):
        probs = tuple(f32(rng.choice((0.0, 0.25, 0.5, 1.0, 1.5, 1e-9, rng.random()))) for _ in range(rng.randint(1, 5)))
        assert reachable_children(probs) == _reachable_by_choose(probs), probs


# ------------------------------------------------------------------ engine


def test_origins_follow_preorder_and_paths():
    tree = parse_tree("seqm2(selm2(mf(), ml()), repeat(2, mr()))")
    o = origin_of(tree)
    assert o == Origin(0, (Origin(1, (Origin(2, ()), Origin(3, ()))), Origin(4, (Origin(5, ()),))))
    assert origin_at(o, ()) is o
    assert origin_at(o, (0, 1)).index == 3 and origin_at(o, (1, 0)).index == 5


def test_remap_keeps_reused_subtrees_and_gives_new_nodes_the_rewritten_ones():
    tree = parse_tree("seqm2(selm2(mf(), ml()), repeat(2, mr()))")
    o = origin_of(tree)
    sel, rep = tree.children
    new = Sel((rep.child, Seq((sel.children[1], Fixed(Status.SUCCESS)))))
    assert remap(tree, o, new) == Origin(0, (Origin(5, ()), Origin(0, (Origin(3, ()), Origin(0, ())))))
    # A subtree reused as the whole result keeps its own origin.
    assert remap(tree, o, rep) == Origin(4, (Origin(5, ()),))


def test_rebuild_and_collapse_note():
    a, b = Move(3), Move(1)
    assert rebuild(Seq((a, b, a)), (a, b)) == Seq((a, b))
    assert rebuild(Sel((a, b)), (b,)) is b
    assert rebuild(Seq((a, b)), ()) == Fixed(Status.SUCCESS)
    assert rebuild(Sel((a, b)), ()) == Fixed(Status.FAILURE)
    assert collapse_note(Seq((a, b)), (a,)) == "; seqm2 is left with one child, which replaces it"
    assert collapse_note(Sel((a, b, a)), (a,)) == "; selm3 is left with one child, which replaces it"
    assert collapse_note(Seq((a, b)), ()) == "; seqm2 is left with no children: successl()"
    assert collapse_note(Sel((a, b)), ()) == "; selm2 is left with no children: failurel()"
    assert collapse_note(Seq((a, b, a)), (a, b)) == ""


def test_rules_order_and_ranges():
    assert rules() == RULES
    ranged = rules(assume_ranges=True)
    k = ranged.index(assumed_ranges)
    assert ranged[k - 1] is static_compares and ranged[:k] + ranged[k + 1:] == RULES
    assert RANGE_RULES == (assumed_ranges,) and assumed_ranges.assume_ranges and not static_compares.assume_ranges


def test_a_rule_that_does_not_apply_returns_its_input():
    tree = parse_tree("seqm2(ifgecon(density, 0.5), mf())")
    for rule in RULES + RANGE_RULES:
        assert rule(tree) is tree, rule.name
    assert simplify(tree) == tree


# ------------------------------------------------- the guarantee, quickly

QUICK_SEEDS, QUICK_TICKS = range(40), 30
RULE_SEEDS, RULE_CASES = range(400), 8  # each rule alone: its first RULE_CASES rewrites
# The trees come from kbt.randtree alone: built once, at import.
TREES = {seed: random_case(seed) for seed in RULE_SEEDS}


def _check(tree, out, seed, ranges):
    inputs, draws = random_trace(tree, QUICK_TICKS, np.random.default_rng(seed), ranges=ranges)
    diff = same_behaviour(tree, out, inputs, draws)
    assert diff is None, f"seed {seed}: {diff}\n{format_tree(tree, True)}{format_tree(out, True)}"


@pytest.mark.parametrize("ranges", [False, True])
def test_a_fixed_sample_of_trees_behaves_exactly_like_the_originals(ranges):
    changed = 0
    for seed in QUICK_SEEDS:
        tree = TREES[seed]
        out = explain(tree, ranges).tree
        _check(tree, out, seed, ranges)
        assert tree_bytes(out) <= tree_bytes(tree) and depth(out) <= depth(tree), seed
        assert simplify(out, ranges) == out, seed
        changed += out != tree
    assert changed > len(QUICK_SEEDS) // 2


@pytest.mark.parametrize("rule", RULES + RANGE_RULES, ids=lambda r: r.name)
def test_each_rule_alone_on_a_fixed_sample(rule):
    applied = 0
    for seed in RULE_SEEDS:
        tree = TREES[seed]
        out = rule(tree)
        if out is tree:
            continue
        assert out != tree and validate(out) == [], seed
        _check(tree, out, seed, rule.assume_ranges)
        applied += 1
        if applied == RULE_CASES:
            break
    assert applied == RULE_CASES, (rule.name, applied)


def test_probm_draw_streams_are_the_interpreters():
    # Untagged probms get their pre-order position as tag; tagged ones keep theirs.
    tree = Seq((Prob((0.5,), (Move(3), Move(1))), Prob((1.5,), (Move(1), Move(2))),
                Prob((0.5,), (Move(2), Move(3)), tag=7)))
    out = simplify(tree)
    assert out == Seq((Prob((0.5,), (Move(3), Move(1)), tag=0), Move(1), Prob((0.5,), (Move(2), Move(3)), tag=7)))
    tagged = Seq((Prob((0.5,), (Move(3), Move(1)), tag=4), Prob((0.5,), (Move(1), Move(2)), tag=2)))
    assert simplify(tagged) is tagged
    nested = Prob((0.5,), (Prob((0.5,), (Move(3), Move(1))), Prob((0.5,), (Move(1), Move(2)))))
    assert [n.tag for n in walk(simplify(nested)) if isinstance(n, Prob)] == [0, 1, 2]
    partly = Seq((Prob((0.5,), (Move(3), Move(1)), tag=5), Prob((0.5,), (Move(1), Move(2)))))
    assert [n.tag for n in walk(simplify(partly)) if isinstance(n, Prob)] == [5, 1]
