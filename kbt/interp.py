"""The reference interpreter: REFERENCE section 1, one robot, plain Python.

This is the executable statement of what a tree means.  The simulator's
vectorised tree, the simplifier and the C runtime are each tested against it,
so it is written for clarity, not speed.

Randomness is passed in: `draw(key)` returns r in [0, 1) for a probm node that
makes a fresh choice, where `key` is the node's draw stream (`Prob.tag`, or its
pre-order position among probm nodes when untagged).  A node is ticked at most
once per tick, so a probm draws at most once per tick.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .nodes import (
    MOTORS,
    N_ENTRIES,
    Compare,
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
    walk,
)

SUCCESS, FAILURE, RUNNING = Status.SUCCESS, Status.FAILURE, Status.RUNNING
Draw = Callable[[int], float]


def choose(probs: Sequence[float], r: float) -> int:
    """probm's choice for draw r: the first child whose cumulative sum exceeds r.

    Sums are accumulated in single precision, as on the kilobot; the last
    child takes the remainder.
    """
    acc = np.float32(0.0)
    r32 = np.float32(r)
    for i, p in enumerate(probs):
        acc = np.float32(acc + np.float32(p))
        if acc > r32:
            return i
    return len(probs)


class Interpreter:
    """Ticks one tree for one robot, keeping each node's memory.

    State is per position in the tree (pre-order id), not per node value, so
    equal subtrees in different places keep separate memories.
    """

    def __init__(self, tree: Node):
        self.tree = tree
        self.nodes: list[Node] = list(walk(tree))
        self._kids: list[tuple[int, ...]] = []
        self._key: list[int] = []
        # Pre-order ids: walk() and this loop visit nodes in the same order.
        next_id = 0

        def number(n: Node) -> int:
            nonlocal next_id
            me = next_id
            next_id += 1
            self._kids.append(())
            kids = tuple(number(c) for c in n.children)
            self._kids[me] = kids
            return me

        number(tree)
        probm_ordinal = 0
        for n in self.nodes:
            if isinstance(n, Prob):
                self._key.append(n.tag if n.tag is not None else probm_ordinal)
                probm_ordinal += 1
            else:
                self._key.append(-1)
        self.reset()

    def reset(self) -> None:
        # seqm/selm: the child to resume at; probm: the running child or -1;
        # repeat: successes still to go (0 when not running).
        self.memory: list[int] = [
            -1 if isinstance(n, Prob) else 0 for n in self.nodes
        ]

    def tick(self, bb: list[float], draw: Draw) -> Status:
        """One control step: zero `motors`, tick the root, return its status.

        `bb` holds single-precision values (see kbt.nodes: rounding happens
        where values enter, not here).
        """
        bb[MOTORS] = 0.0
        return self._tick(0, bb, draw)

    def _tick(self, i: int, bb: list[float], draw: Draw) -> Status:
        node = self.nodes[i]
        kids = self._kids[i]
        match node:
            case Seq() | Sel():
                stop = FAILURE if isinstance(node, Seq) else SUCCESS
                j = self.memory[i]
                while j < len(kids):
                    s = self._tick(kids[j], bb, draw)
                    if s == RUNNING:
                        self.memory[i] = j
                        return RUNNING
                    if s == stop:
                        self.memory[i] = 0
                        return stop
                    j += 1
                self.memory[i] = 0
                return SUCCESS if stop == FAILURE else FAILURE
            case Prob(probs=probs):
                j = self.memory[i]
                if j < 0:
                    j = choose(probs, f32(draw(self._key[i])))
                s = self._tick(kids[j], bb, draw)
                self.memory[i] = j if s == RUNNING else -1
                return s
            case Repeat(count=count):
                if self.memory[i] == 0:
                    self.memory[i] = count
                s = self._tick(kids[0], bb, draw)
                if s == FAILURE:
                    self.memory[i] = 0
                    return FAILURE
                if s == RUNNING:
                    return RUNNING
                self.memory[i] -= 1
                return SUCCESS if self.memory[i] == 0 else RUNNING
            case Decorator(result=result):
                s = self._tick(kids[0], bb, draw)
                return RUNNING if s == RUNNING else result
            case Fixed(result=result):
                return result
            case Move(motor=motor):
                if bb[MOTORS] != 0.0:
                    return RUNNING
                bb[MOTORS] = float(motor)
                return SUCCESS
            case Compare(op=op, left=a, right=b):
                x = bb[a.index] if isinstance(a, Entry) else a.value
                y = bb[b.index] if isinstance(b, Entry) else b.value
                return SUCCESS if (x < y if op == "lt" else x >= y) else FAILURE
            case Set(entry=w, value=k):
                bb[w] = k
                return SUCCESS
        raise TypeError(f"unknown node {node!r}")


def run_trace(
    tree: Node,
    inputs: np.ndarray,
    draw: Callable[[int, int], float],
) -> tuple[np.ndarray, np.ndarray]:
    """Tick `tree` over a trace of sensor inputs.

    `inputs` has shape (ticks, 7): entries 3..9 for each tick, which are
    rounded to single precision.  `draw(tick, key)` gives probm draws.
    Returns (statuses, blackboards): shape (ticks,) and (ticks, 10), the root
    status and the whole blackboard after each tick.
    """
    interp = Interpreter(tree)
    bb = [0.0] * N_ENTRIES
    ticks = len(inputs)
    statuses = np.zeros(ticks, dtype=np.int8)
    boards = np.zeros((ticks, N_ENTRIES), dtype=np.float32)
    for t in range(ticks):
        bb[3:] = [float(v) for v in np.asarray(inputs[t], dtype=np.float32)]
        statuses[t] = interp.tick(bb, lambda key, t=t: draw(t, key))
        boards[t] = bb
    return statuses, boards
