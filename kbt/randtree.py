"""Random trees and random inputs, for property tests and benchmarks.

Covers every node kind (generic comparisons, probm, set, composites longer
than evolution makes) and favours the values where semantics are delicate:
ties between an entry and a constant, probabilities summing past 1, repeat
counts of 1.
"""

from __future__ import annotations

import random

import numpy as np

from .nodes import (
    MOTOR_FORWARD,
    MOTOR_LEFT,
    MOTOR_RIGHT,
    WRITABLE,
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
    f32,
    tag_probms,
)

# A small pool of values shared by constants and inputs, so that comparisons
# often tie.  All are exact in single precision or rounded on the way in.
VALUE_POOL = (0.0, 1.0, -1.0, 0.5, -0.5, 0.25, 0.1, -0.05853, 2.0)


def random_value(rng: random.Random) -> float:
    r = rng.random()
    if r < 0.6:
        return f32(rng.choice(VALUE_POOL))
    if r < 0.95:
        return f32(rng.uniform(-1.0, 1.0))
    return f32(rng.choice((-1, 1)) * 10 ** rng.uniform(-8, 8))


def random_prob(rng: random.Random) -> float:
    return f32(rng.choice((0.0, 0.25, 0.5, 1.0, 1.5, rng.random(), rng.random())))


def _entry(rng: random.Random) -> Entry:
    return Entry(rng.randint(1, 9))


def random_leaf(rng: random.Random) -> Node:
    r = rng.random()
    if r < 0.35:
        return Move(rng.choice((MOTOR_FORWARD, MOTOR_LEFT, MOTOR_RIGHT)))
    if r < 0.45:
        return Fixed(rng.choice((Status.SUCCESS, Status.FAILURE)))
    if r < 0.6:
        return Set(rng.choice(WRITABLE), random_value(rng))
    op = rng.choice(("lt", "ge"))
    layout = rng.random()
    if layout < 0.4:
        return Compare(op, _entry(rng), _entry(rng))
    if layout < 0.8:
        return Compare(op, _entry(rng), Const(random_value(rng)))
    return Compare(op, Const(random_value(rng)), _entry(rng))


def random_tree(rng: random.Random, max_depth: int = 6, max_arity: int = 5, p_leaf: float = 0.3) -> Node:
    """A random valid tree, probm nodes tagged in pre-order."""
    return tag_probms(_grow(rng, max_depth, max_arity, p_leaf))


def _grow(rng: random.Random, depth: int, max_arity: int, p_leaf: float) -> Node:
    if depth <= 1 or rng.random() < p_leaf:
        return random_leaf(rng)
    kind = rng.random()
    if kind < 0.6:
        n = rng.randint(2, max_arity)
        kids = tuple(_grow(rng, depth - 1, max_arity, p_leaf) for _ in range(n))
        r = rng.random()
        if r < 0.4:
            return Seq(kids)
        if r < 0.8:
            return Sel(kids)
        return Prob(tuple(random_prob(rng) for _ in range(n - 1)), kids)
    child = _grow(rng, depth - 1, max_arity, p_leaf)
    if kind < 0.8:
        return Repeat(rng.choice((1, 2, 3, rng.randint(1, 9), rng.randint(1, 255))), child)
    return Decorator(rng.choice((Status.SUCCESS, Status.FAILURE)), child)


def random_inputs(rng: np.random.Generator, ticks: int, ranges: bool = False) -> np.ndarray:
    """Sensor inputs for entries 3..9, shape (ticks, 7), single precision.

    Every entry mixes pool values (ties with the constants), continuous ones in
    [-1.5, 1.5] and, now and then, magnitudes from 1e-8 to 1e8 of either sign:
    kbt's guarantees hold for any finite inputs, so the tests must not draw
    only what the robot produces.  The binary sensors (entries 3..5) are 0 or 1
    half the time, as on the robot.  With `ranges`, the inputs keep to the
    ranges `kbt simplify --assume-ranges` relies on: entries 3..5 are 0 or 1
    and density (entry 6) is >= 0.
    """
    pool = np.array(VALUE_POOL, dtype=np.float32)
    shape = (ticks, 7)
    r = rng.random(shape)
    wide = rng.choice((-1.0, 1.0), shape) * 10.0 ** rng.uniform(-8, 8, shape)
    out = np.where(r < 0.55, pool[rng.integers(0, len(pool), shape)],
                   np.where(r < 0.95, rng.uniform(-1.5, 1.5, shape), wide)).astype(np.float32)
    binary = rng.integers(0, 2, (ticks, 3)).astype(np.float32)
    if ranges:
        out[:, :3] = binary
        out[:, 3] = np.abs(out[:, 3])
    else:
        out[:, :3] = np.where(rng.random((ticks, 3)) < 0.5, binary, out[:, :3])
    return out


def random_clauses(rng: random.Random, max_clauses: int = 4, max_length: int = 6) -> Node:
    """A tree shaped like an evolved controller: a selector (or sequence) of
    sequence clauses built from a pool of two or three comparisons (and their
    negations), moves, sets and short repeats.

    Conditions recur within a clause and across clauses, and several moves in a
    clause make sequences stop at a RUNNING child and resume on the next tick:
    the states in which what is known about a condition must be forgotten.
    """
    pool = []
    while len(pool) < rng.randint(2, 3):
        leaf = random_leaf(rng)
        if isinstance(leaf, Compare):
            pool.append(leaf)

    def item() -> Node:
        r = rng.random()
        if r < 0.45:
            c = rng.choice(pool)
            return Compare(rng.choice(("lt", "ge")), c.left, c.right)
        if r < 0.8:
            return Move(rng.choice((MOTOR_FORWARD, MOTOR_LEFT, MOTOR_RIGHT)))
        if r < 0.9:
            return Set(rng.choice(WRITABLE), random_value(rng))
        mover = Move(rng.choice((MOTOR_FORWARD, MOTOR_LEFT, MOTOR_RIGHT)))
        if rng.random() < 0.5:
            return Repeat(rng.randint(2, 3), mover)
        return Decorator(rng.choice((Status.SUCCESS, Status.FAILURE)), mover)

    clauses = tuple(Seq(tuple(item() for _ in range(rng.randint(2, max_length))))
                    for _ in range(rng.randint(2, max_clauses)))
    return tag_probms(Sel(clauses) if rng.random() < 0.75 else Seq(clauses))
