"""The paper's fittest tree (Fig 5), and every example tree in trees/."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_simplify_support import random_trace, same_behaviour

from kbt.interp import run_trace
from kbt.io import read_tree
from kbt.nodes import (
    DETECTED_FOOD,
    SCRATCHPAD,
    SEND_SIGNAL,
    Compare,
    Const,
    Entry,
    Move,
    Seq,
    count_nodes,
    depth,
    read_entries,
    tree_bytes,
    walk,
)
from kbt.simplify import explain_text, simplify

ROOT = Path(__file__).resolve().parent.parent
TREES = ROOT / "trees"
FIG5 = TREES / "paper_fig5.bt"


def test_fig5_has_the_papers_three_clauses():
    original = read_tree(str(FIG5))
    out = simplify(original)
    c1, c2, c3 = out.children
    # Clause 1 compares detected_food with the constant 0.
    assert c1 == Seq((Compare("ge", Const(0.0), Entry(DETECTED_FOOD)), Move(3)))
    # Clause 2: one flat sequence, no ifgevar(x, x), nothing read from
    # scratchpad or send_signal.
    assert isinstance(c2, Seq) and all(not n.children for n in c2.children)
    compares = [n for n in c2.children if isinstance(n, Compare)]
    assert compares and all(n.left != n.right for n in compares)
    assert not read_entries(c2) & {SCRATCHPAD, SEND_SIGNAL}
    # Clause 3 unchanged.
    assert c3 == original.children[2]
    assert (count_nodes(original), tree_bytes(original), depth(original)) == (24, 119, 6)
    assert (count_nodes(out), tree_bytes(out), depth(out)) == (19, 105, 4)


def test_fig5_keeps_the_second_check_the_hand_version_dropped_and_needs_it():
    """The automatic clause 2 is the paper's seqm8 plus one condition:
    ml, c, mf, [c], ml, mf, c, mf, mf with c = ifge(delta_dist_food, 0).
    The bracketed c runs a tick after the first (mf between them returns
    RUNNING: ml moved already), on new sensor values, so dropping it changes
    what the robot does."""
    original = read_tree(str(FIG5))
    auto = simplify(original)
    hand = read_tree(str(TREES / "paper_fig5_simplified.bt"))
    c2 = auto.children[1].children
    without = Seq(c2[:3] + c2[4:])
    assert auto.children[0] == hand.children[0] and auto.children[2] == hand.children[2]
    assert without == hand.children[1]
    assert c2[3] == c2[1] == Compare("ge", Entry(8), Const(0.0))

    # The counterexample: detected_food = 1 throughout (clause 1 fails),
    # delta_dist_food = 0 on tick 0 and -0.1 on tick 1, all else 0.
    inputs = np.zeros((4, 7), np.float32)
    inputs[:, DETECTED_FOOD - 3] = 1
    inputs[1, 8 - 3] = -0.1
    runs = {name: run_trace(t, inputs, lambda tick, key: 0.0)
            for name, t in (("original", original), ("auto", auto), ("hand", hand))}
    status = {k: v[0].tolist() for k, v in runs.items()}
    motors = {k: v[1][:, 0].tolist() for k, v in runs.items()}
    # tick 0: ml, check ok, mf RUNNING.  tick 1: mf, then the second check
    # fails in the original: clause 2 fails, clause 3's ml returns RUNNING;
    # the hand version goes on to ml (RUNNING) instead.  tick 2: clause 3's
    # repeat fails (delta_dist_nest 0 is not < -0.0585): the original root
    # FAILS where the hand version is RUNNING; tick 3 it turns left, the
    # hand version goes forward.
    assert status["original"] == status["auto"] == [2, 2, 1, 2]
    assert status["hand"] == [2, 2, 2, 2]
    assert motors["original"] == motors["auto"] == [1.0, 3.0, 1.0, 1.0]
    assert motors["hand"] == [1.0, 3.0, 1.0, 3.0]


def test_fig5_explain_names_lines_and_reasons():
    text = FIG5.read_text(encoding="utf-8")
    result = explain_text(text, str(FIG5))
    lines = [f"line {r.line}: {r.reason}" for r in result.rewrites]
    assert lines[0] == ("line 5: send_signal is never written (always 0.0), so "
                        "ifgevar(send_signal, detected_food) is ifge(0.0, detected_food)")
    assert any(s.startswith("line 17: ifgevar(delta_dist_nest, delta_dist_nest) compares") for s in lines)
    assert all(text.splitlines()[r.line - 1][r.column - 1:].startswith(("ifgevar", "seqm", "successl"))
               for r in result.rewrites)
    assert str(result.before) == "24 nodes, 119 bytes, depth 6"
    assert str(result.after) == "19 nodes, 105 bytes, depth 4"


@pytest.mark.parametrize("path", sorted(TREES.glob("*.bt")), ids=lambda p: p.name)
def test_every_example_tree_simplifies_to_an_equivalent_tree(path: Path):
    tree = read_tree(str(path))
    out = simplify(tree)
    assert simplify(out) == out
    assert tree_bytes(out) <= tree_bytes(tree) and depth(out) <= depth(tree)
    for seed in range(30):
        inputs, draws = random_trace(tree, 200, np.random.default_rng(seed))
        assert same_behaviour(tree, out, inputs, draws) is None
    assert all(n.tag is not None for n in walk(out) if hasattr(n, "tag"))
