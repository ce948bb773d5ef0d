"""Helpers shared by the simplify tests (no tests here): random cases, traces, and the
behaviour the guarantee is about."""

from __future__ import annotations

import random

import numpy as np

from kbt.interp import run_trace
from kbt.nodes import Compare, Prob, count_nodes, walk, with_children
from kbt.randtree import random_clauses, random_inputs, random_tree
from kbt.simplify.analysis import cumulative

# (max_depth, max_arity, p_leaf): bushy shallow trees, and thin ones reaching
# the kilobot's depth limit of 31.
SHAPES = ((6, 5, 0.3), (8, 4, 0.35), (31, 2, 0.3), (31, 3, 0.42))
MIN_NODES, MAX_NODES = 5, 160  # something to simplify; quick to interpret


def random_case(seed: int):
    """A random tree of a size the interpreter runs quickly, from one seed.

    Every third tree draws its comparisons from a pool of three (and their
    negations), so that conditions repeat as they do in evolved trees; every
    fifth is shaped like an evolved controller (`randtree.random_clauses`):
    clauses of a few recurring conditions and several moves, so sequences stop
    at RUNNING children and resume on later ticks, with new sensor values.
    """
    rng = random.Random(seed)
    if seed % 5 == 4:
        return random_clauses(rng)
    shape = SHAPES[seed % len(SHAPES)]
    while True:
        tree = random_tree(rng, *shape)
        if MIN_NODES <= count_nodes(tree) <= MAX_NODES:
            break
    if seed % 3 == 2:
        pool = [n for n in walk(tree) if isinstance(n, Compare)][:3]
        if pool:
            tree = _recompare(tree, pool, rng)
    return tree


def _recompare(node, pool, rng):
    if isinstance(node, Compare):
        c = rng.choice(pool)
        return Compare(rng.choice(("lt", "ge")), c.left, c.right)
    if not node.children:
        return node
    return with_children(node, tuple(_recompare(c, pool, rng) for c in node.children))


def draw_table(tree, ticks: int, rng: np.random.Generator) -> np.ndarray:
    """Draws per (tick, probm tag): uniform values mixed with the edges of
    every probm's running sums, 0, and draws that round to 1.0 in single
    precision -- where a wrong reachability judgement would show."""
    tags = [n.tag for n in walk(tree) if isinstance(n, Prob)]
    width = max(tags, default=-1) + 1
    edges = {0.0, 0.5, 1 - 2.0**-30, 1 - 2.0**-24}
    for n in walk(tree):
        if isinstance(n, Prob):
            for a in cumulative(n.probs):
                a = float(a)
                if 0 <= a < 1:
                    edges.update((a, float(np.nextafter(np.float32(a), np.float32(0)))))
    edges = np.array(sorted(edges))
    table = rng.random((ticks, max(width, 1)))
    pick = rng.random(table.shape) < 0.4
    table[pick] = edges[rng.integers(0, len(edges), int(pick.sum()))]
    return table


def random_trace(tree, ticks: int, rng: np.random.Generator, ranges: bool = False):
    inputs = random_inputs(rng, ticks, ranges)
    return inputs, draw_table(tree, ticks, rng)


def behaviour(tree, inputs: np.ndarray, draws: np.ndarray):
    """What the guarantee promises is the same: root status, motors and
    send_signal after every tick."""
    statuses, boards = run_trace(tree, inputs, lambda t, key: float(draws[t, key]))
    return statuses, boards[:, 0].copy(), boards[:, 2].copy()


def same_behaviour(a, b, inputs, draws) -> str | None:
    """None if the trees behave alike on this trace, else the first difference."""
    for name, x, y in zip(("status", "motors", "send_signal"), behaviour(a, inputs, draws),
                          behaviour(b, inputs, draws)):
        bad = np.flatnonzero(x != y)
        if len(bad):
            t = int(bad[0])
            return f"tick {t}: {name} {x[t]} != {y[t]}"
    return None
