"""kbt size: the resource model of REFERENCE section 6 and the CI-facing command."""

from __future__ import annotations

import json
import math
import os
import random
import re
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from kbt.cli import main
from kbt.encode import encode
from kbt.format import format_tree
from kbt.io import read_tree
from kbt.nodes import (
    MAX_ARITY,
    Compare,
    Const,
    Decorator,
    Entry,
    Fixed,
    Move,
    Node,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    count_nodes,
    node_name,
    tree_bytes,
)
from kbt.parse import parse_tree
from kbt.randtree import random_tree
from kbt.resources import Budget, derating, resources
from kbt.size import Subtree, largest_subtrees, size_report

ROOT = Path(__file__).resolve().parent.parent
TREES = sorted((ROOT / "trees").glob("*.bt"))
LEAF = Move(3)


def _node_bytes(text: str) -> int:
    """Bytes of the top node alone: the tree's bytes less its leaf children's 2 each."""
    tree = parse_tree(text, "<test>")
    return tree_bytes(tree) - sum(tree_bytes(c) for c in tree.children)


# REFERENCE section 6, row by row.
PAPER_TABLE = [
    ("seqm2(mf(), mf())", 7), ("selm2(mf(), mf())", 7),
    ("seqm3(mf(), mf(), mf())", 9), ("selm3(mf(), mf(), mf())", 9),
    ("seqm4(mf(), mf(), mf(), mf())", 11), ("selm4(mf(), mf(), mf(), mf())", 11),
    ("probm2(0.5, mf(), mf())", 11), ("probm3(0.2, 0.5, mf(), mf(), mf())", 17),
    ("probm4(0.1, 0.2, 0.3, mf(), mf(), mf(), mf())", 23),
    ("mf()", 2), ("ml()", 2), ("mr()", 2), ("successl()", 2), ("failurel()", 2),
    ("ifltvar(scratchpad, density)", 4), ("ifgevar(scratchpad, density)", 4),
    ("ifltcon(density, 0.5)", 7), ("ifgecon(density, 0.5)", 7), ("set(scratchpad, 1)", 7),
    ("repeat(3, mf())", 6), ("successd(mf())", 4), ("failured(mf())", 4),
    # generic comparisons, sized by their encoding: a constant and an entry
    ("iflt(0.5, density)", 7), ("ifge(0.5, density)", 7),
]


@pytest.mark.parametrize("text,size", PAPER_TABLE, ids=[t for t, _ in PAPER_TABLE])
def test_node_sizes_are_the_papers_table(text, size):
    assert _node_bytes(text) == size
    # and the image the runtime ticks has exactly that many bytes
    tree = parse_tree(text, "<test>")
    assert len(encode(tree)) == tree_bytes(tree)


def test_longer_composites_follow_the_formulas():
    for n in range(2, MAX_ARITY + 1):
        kids = (LEAF,) * n
        assert tree_bytes(Seq(kids)) - 2 * n == 3 + 2 * n
        assert tree_bytes(Sel(kids)) - 2 * n == 3 + 2 * n
        assert tree_bytes(Prob((0.5,) * (n - 1), kids)) - 2 * n == 3 + 4 * (n - 1) + 2 * n


def test_paper_fig5_figures():
    r = resources(read_tree(str(ROOT / "trees" / "paper_fig5.bt")))
    assert (r.nodes, r.tr_size, r.depth, r.tr_stack) == (24, 119, 6, 96)
    assert r.r_usage == pytest.approx(96 / 500) and r.k == 1.0


def test_r_usage_is_the_larger_share_and_stack_is_depth_times_per_level():
    rng = random.Random(61)
    for _ in range(500):
        tree = random_tree(rng, max_depth=rng.randint(1, 9), max_arity=6)
        b = Budget(rng.randint(50, 2000), rng.randint(50, 600), rng.randint(1, 32))
        r = resources(tree, b)
        assert r.tr_size == len(encode(tree))
        assert r.tr_stack == r.depth * b.stack_per_level
        assert r.r_usage == max(r.tr_size / b.tree_bytes, r.tr_stack / b.stack_bytes)
        assert r.k == derating(r.r_usage)


@pytest.mark.parametrize("usage,k", [(0.0, 1.0), (0.5, 1.0), (0.7499, 1.0), (0.75, 1.0), (0.875, 0.5),
                                     (1.0, 0.0), (1.5, 0.0)])
def test_derating(usage, k):
    assert derating(usage) == pytest.approx(k)


def test_budget_defaults_are_the_papers_and_must_be_positive():
    assert Budget() == Budget(1024, 500, 16)
    assert Budget().max_depth() == 31
    with pytest.raises(ValueError, match="budget stack_per_level must be positive, got 0"):
        Budget(stack_per_level=0)
    with pytest.raises(ValueError, match="budget tree_bytes must be positive, got -1"):
        Budget(tree_bytes=-1)
    with pytest.raises(ValueError, match="budget stack_bytes must be positive, got 0"):
        Budget(stack_bytes=0)


def _subtree(tree: Node, path: tuple[int, ...]) -> Node:
    for i in path:
        tree = tree.children[i]
    return tree


def test_largest_subtrees_are_disjoint_heaviest_first_and_greedy():
    rng = random.Random(62)
    for _ in range(400):
        tree = random_tree(rng, max_depth=rng.randint(1, 7), max_arity=5)
        top = rng.randint(0, 5)
        subs = largest_subtrees(tree, top)
        assert len(subs) <= top
        for s in subs:
            assert s.path and tree_bytes(_subtree(tree, s.path)) == s.bytes
            assert s.share == s.bytes / tree_bytes(tree)
            assert parse_tree(s.text, "<sub>") == _subtree(tree, s.path)
        assert [s.bytes for s in subs] == sorted((s.bytes for s in subs), reverse=True)
        for a in subs:
            for b in subs:
                assert a is b or a.path[: len(b.path)] != b.path, "one listed subtree inside another"
        if tree.children and len(subs) < top:
            # fewer than asked: every subtree is inside a listed one
            assert all(any(p[: len(s.path)] == s.path for s in subs) for p in _paths(tree))


def _paths(tree: Node, prefix: tuple[int, ...] = ()) -> list[tuple[int, ...]]:
    out = []
    for i, c in enumerate(tree.children):
        out.append(prefix + (i,))
        out.extend(_paths(c, prefix + (i,)))
    return out


def test_report_verdict_and_binding_budget():
    tree = Seq(tuple(Set(1, 0.5) for _ in range(60)))  # 3 + 120 + 420 bytes, depth 2
    rep = size_report(tree, "t", max_usage=0.5)
    assert rep.resources.tr_size == 543 and rep.binding == "tree" and not rep.ok  # 0.530 > 0.5
    assert size_report(tree, "t", Budget(tree_bytes=10000)).binding == "stack"  # 0.054 < 32 / 500
    assert size_report(tree, "t", max_usage=0.75).ok
    d = rep.as_dict()
    assert d["tr_size"] == 543 and d["ok"] is False and d["budget"]["tree_bytes"] == 1024


# --------------------------------------------------------------------------
# The command


def run(*args: str, stdin: str | None = None):
    return CliRunner().invoke(main, ["size", *args], input=stdin)


def test_size_json_figures_and_exit_0():
    res = run("--json", *map(str, TREES))
    assert res.exit_code == 0, res.stderr
    reports = json.loads(res.stdout)
    assert [r["file"] for r in reports] == list(map(str, TREES))
    for r, path in zip(reports, TREES):
        assert r["tr_size"] == tree_bytes(read_tree(str(path))) and r["ok"]


def test_size_table_shows_figures_and_largest_subtrees():
    res = run(str(ROOT / "trees" / "paper_fig5.bt"))
    assert res.exit_code == 0
    out = res.stdout
    for text in ("119 / 1024", "96 / 500", "0.192", "largest subtrees", "seqm3", "at 2", "16 bytes a level"):
        assert text in out, text


def test_size_over_the_limit_exits_1_and_says_why():
    big = "seqm40(" + ", ".join(["set(scratchpad, 0.5)"] * 40) + ")"  # 363 bytes: r_usage 0.354
    res = run("--max-usage", "0.3", "-", stdin=big)
    assert res.exit_code == 1
    assert "OVER" in res.stdout and "<stdin>: r_usage 0.354 is over --max-usage 0.3 (tree budget)" in res.stderr
    assert run("-", stdin=big).exit_code == 0
    # budget options move the verdict
    assert run("--tree-budget", "400", "-", stdin=big).exit_code == 1
    assert run("--stack-per-level", "400", "-", stdin="mf()").exit_code == 1  # 400 / 500


def test_size_bad_input_exits_2_after_reporting_the_good_files(tmp_path):
    bad = tmp_path / "bad.bt"
    bad.write_text("seqm2(mf(),\n")
    res = run("--json", str(ROOT / "trees" / "forward.bt"), str(bad), str(tmp_path / "missing.bt"))
    assert res.exit_code == 2
    assert [r["file"] for r in json.loads(res.stdout)] == [str(ROOT / "trees" / "forward.bt")]
    assert f"{bad}:1:12: unexpected end of file" in res.stderr and "missing.bt: no such file" in res.stderr
    assert "Traceback" not in res.stderr
    assert run("-", "-", stdin="mf()").exit_code == 2
    assert run("--max-usage", "0", "-", stdin="mf()").exit_code == 2


def test_precommit_style_invocation_on_the_examples():
    """What the README's pre-commit hook runs: the real process, every example file."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    files = [str(p.relative_to(ROOT)) for p in TREES]
    done = subprocess.run([sys.executable, "-m", "kbt", "size", "--max-usage", "0.75", *files],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert all(f in done.stdout for f in files)
    over = subprocess.run([sys.executable, "-m", "kbt", "size", "--max-usage", "0.1", *files],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120, check=False)
    assert over.returncode == 1 and "is over --max-usage 0.1" in over.stderr


def test_every_node_kind_is_sized():
    kinds = [Seq((LEAF, LEAF)), Sel((LEAF, LEAF)), Prob((0.5,), (LEAF, LEAF)), Repeat(2, LEAF),
             Decorator(Status.SUCCESS, LEAF), Fixed(Status.FAILURE), LEAF, Set(2, 1.0),
             Compare("lt", Entry(1), Entry(2)), Compare("ge", Entry(1), Const(0.5)),
             Compare("lt", Const(0.5), Entry(2))]
    for k in kinds:
        assert resources(k).tr_size == len(encode(k))


# --------------------------------------------------------------------------
# Limits: every verdict on, just below and just above its boundary


def _below(x: float) -> float:
    return math.nextafter(x, -math.inf)


def _above(x: float) -> float:
    return math.nextafter(x, math.inf)


def test_a_tree_exactly_at_the_usage_limit_is_within_it():
    rng = random.Random(63)
    for _ in range(200):
        tree = random_tree(rng, max_depth=rng.randint(1, 9), max_arity=6)
        r = resources(tree).r_usage
        assert size_report(tree, "t", max_usage=r).ok
        assert size_report(tree, "t", max_usage=_above(r)).ok
        assert not size_report(tree, "t", max_usage=_below(r)).ok
    # Budgets a tree fills exactly: r_usage 1.0, within --max-usage 1 and not within 0.99.
    tree = parse_tree("seqm2(mf(), ml())")  # 11 bytes, depth 2
    exact = Budget(tree_bytes=11, stack_bytes=10_000)
    assert resources(tree, exact).r_usage == 1.0 and size_report(tree, "t", exact, max_usage=1.0).ok
    assert not size_report(tree, "t", exact, max_usage=0.99).ok
    assert not size_report(tree, "t", Budget(tree_bytes=10), max_usage=1.0).ok


def test_size_exit_code_at_the_limit():
    big = "seqm40(" + ", ".join(["set(scratchpad, 0.5)"] * 40) + ")"
    r = resources(parse_tree(big)).r_usage
    assert run("--max-usage", repr(r), "-", stdin=big).exit_code == 0
    assert run("--max-usage", repr(_below(r)), "-", stdin=big).exit_code == 1
    # 768 bytes of 1024 is exactly the default --max-usage 0.75
    padded = _tree_of_bytes(768)
    assert tree_bytes(padded) == 768 and resources(padded).r_usage == 0.75
    assert run("-", stdin=format_tree(padded, True)).exit_code == 0
    assert run("-", stdin=format_tree(_tree_of_bytes(770), True)).exit_code == 1


def _flat(n: int) -> Node | None:
    """A seqm of k sets and moves of exactly n bytes (3 + 2k + 7 sets + 2 moves), or None."""
    for k in range(2, MAX_ARITY + 1):
        for sets in range(k + 1):
            if 3 + 2 * k + 7 * sets + 2 * (k - sets) == n:
                return Seq((Set(1, 0.5),) * sets + (LEAF,) * (k - sets))
    return None


def _tree_of_bytes(n: int) -> Node:
    """A tree of exactly n bytes: one flat seqm, or a seqm2 of two."""
    for a in range(11, n - 7 - 10):
        left, right = _flat(a), _flat(n - 7 - a)
        if left and right:
            return Seq((left, right))
    raise ValueError(n)


@pytest.mark.parametrize("usage", [0.75, 1.0])
def test_derating_around_its_corners(usage):
    assert derating(_below(usage)) == pytest.approx(derating(usage), abs=1e-12)
    assert derating(_above(usage)) == pytest.approx(derating(usage), abs=1e-12)
    assert derating(0.75) == 1.0 and derating(1.0) == 0.0
    assert 0.0 < derating(_below(1.0)) < 1e-12 and derating(_above(1.0)) == 0.0
    assert derating(_above(0.75)) < 1.0


def test_binding_budget_on_a_tie_is_the_tree():
    tree = parse_tree("seqm2(mf(), ml())")  # 11 bytes, depth 2: 32 bytes of stack at 16 a level
    assert size_report(tree, "t", Budget(tree_bytes=11, stack_bytes=32)).binding == "tree"
    assert size_report(tree, "t", Budget(tree_bytes=11, stack_bytes=31)).binding == "stack"
    assert size_report(tree, "t", Budget(tree_bytes=12, stack_bytes=32)).binding == "stack"


def test_json_report_has_the_documented_keys_and_values():
    tree = read_tree(str(ROOT / "trees" / "paper_fig5.bt"))
    rep = size_report(tree)
    assert rep.source == "<tree>" and rep.max_usage == 0.75 and len(rep.largest) == 3
    assert largest_subtrees(tree) == rep.largest  # top 3 by default
    d = rep.as_dict()
    readme = " ".join((ROOT / "README.md").read_text().split())
    documented = re.search(r"`--json` \(a list of reports: `([^`]+)`\)", readme)[1].split(", ")
    assert set(d) == set(documented) | {"max_usage"}
    r = rep.resources
    assert (d["file"], d["nodes"], d["tr_size"], d["depth"], d["tr_stack"], d["r_usage"], d["k"]) == (
        "<tree>", r.nodes, r.tr_size, r.depth, r.tr_stack, r.r_usage, r.k)
    assert (d["binding"], d["ok"], d["max_usage"]) == ("stack", True, 0.75)  # 96/500 > 119/1024
    assert d["budget"] == {"tree_bytes": 1024, "stack_bytes": 500, "stack_per_level": 16}
    for s, js in zip(rep.largest, d["largest"]):
        sub = _subtree(tree, s.path)
        assert js == {"path": ".".join(str(i + 1) for i in s.path), "node": node_name(sub),
                      "nodes": count_nodes(sub), "bytes": tree_bytes(sub), "share": tree_bytes(sub) / 119,
                      "text": format_tree(sub, True).rstrip("\n")}
        assert "\n" not in js["text"] and " " not in js["text"].replace(", ", "")
    assert [s.where for s in size_report(tree, top=5).largest][:3] == [s.where for s in rep.largest]
    assert Subtree((), "x", 1, 2, 1.0, "mf()").where == "root"
    wide = parse_tree("seqm5(mf(), ml(), mr(), mf(), ifltcon(density, 0.5))")
    assert len(size_report(wide).largest) == 3 == len(largest_subtrees(wide))
    assert len(size_report(wide, top=5).largest) == 5
