"""The real-client check: kbt's BT.CPP exports load and tick in BehaviorTree.CPP 4 (behaviortreepy).

For random trees of the nodes the binding can run, BT.CPP ticking the
exported XML on random sensor traces gives the same root status, motors and
blackboard as kbt's reference interpreter, tick for tick.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
from btcpp_client import BtcppRobot, run_btcpp, runnable, verify_xml

from kbt.interp import run_trace
from kbt.nodes import Node, Prob, Repeat, Sel, Seq, walk, with_children
from kbt.parse import parse_tree
from kbt.randtree import random_inputs, random_tree

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "trees").glob("*.bt")) + sorted((ROOT / "tests" / "fixtures" / "interop").glob("*.bt"))


def _no_draw(tick: int, key: int) -> float:
    raise AssertionError("runnable trees have no probm")


def runnable_variant(node: Node, rng: random.Random) -> Node:
    """`node` with repeat replaced by its child and probm by seqm/selm (nodes BT.CPP can run here)."""
    kids = tuple(runnable_variant(c, rng) for c in node.children)
    if isinstance(node, Repeat):
        return kids[0]
    if isinstance(node, Prob):
        return (Seq if rng.random() < 0.5 else Sel)(kids)
    return with_children(node, kids) if kids else node


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_every_exported_example_loads(path):
    tree = parse_tree(path.read_text(encoding="utf-8"), str(path))
    if runnable(tree):
        robot = BtcppRobot(tree)  # instantiated: every node built, every port accepted
        robot.tick([0.0] * 7)
    elif not any(isinstance(n, Prob) for n in walk(tree)):
        assert verify_xml(tree) is None
    else:
        # The binding cannot register a custom control: BT.CPP's verifier must
        # object to KbtProbm and to nothing before it.
        msg = verify_xml(tree)
        assert msg is not None and "KbtProbm" in msg


def test_the_fixtures_include_evolved_trees():
    assert len([p for p in EXAMPLES if "evolved" in p.name]) >= 2


def test_btcpp_agrees_with_the_interpreter_tick_for_tick():
    rng = random.Random(12)
    checked = 0
    for case in range(120):
        tree = runnable_variant(random_tree(rng, max_depth=5), rng)
        inputs = random_inputs(np.random.default_rng(case), 30)
        want_status, want_boards = run_trace(tree, inputs, _no_draw)
        got_status, got_boards = run_btcpp(tree, inputs)
        assert got_status.tolist() == want_status.tolist(), f"case {case}"
        np.testing.assert_array_equal(got_boards.astype(np.float32), want_boards, err_msg=f"case {case}")
        checked += 1
    assert checked == 120


def test_ties_and_extremes_compare_as_kbt_does():
    # Constants that are not exact in decimal (0.1) and tiny/huge ones: the
    # script carries the exact single-precision value.
    text = ("selm4(seqm2(ifgecon(density, 0.1), mr()), seqm2(ifge(-1.5e+20, density), set(scratchpad, 3.4e+38)), "
            "seqm2(ifltcon(density, 1e-08), ml()), mf())")
    tree = parse_tree(text)
    inputs = np.zeros((6, 7), dtype=np.float32)
    inputs[:, 3] = np.float32([0.1, 0.099999994, 1e-8, 0.0, -1.5e20, 2.0])
    want_status, want_boards = run_trace(tree, inputs, _no_draw)
    got_status, got_boards = run_btcpp(tree, inputs)
    assert got_status.tolist() == want_status.tolist()
    np.testing.assert_array_equal(got_boards.astype(np.float32), want_boards)
    assert want_boards[:, 0].tolist() == [2, 3, 3, 1, 0, 2]
    assert want_boards[4, 1] == np.float32(3.4e38)
