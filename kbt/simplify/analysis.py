"""What the rules know about a tree: global facts and per-node summaries.

Every rule asks the same few questions: can this subtree return SUCCESS,
FAILURE or RUNNING; does ticking it change anything anyone can observe; which
values can an entry hold.  The answers are over-approximations of the
reference interpreter's behaviour (kbt/interp.py), so a rewrite justified by
them is exact.

Facts worth stating once:

* A node's memory differs from its initial value only while it is RUNNING,
  and RUNNING always propagates to the root, which resumes the same path on
  the next tick.  So a subtree that can never return RUNNING is stateless: a
  function of the blackboard (and of its probm draws) to a status and writes.
* `motors` is written by moves only and cannot be read by a comparison; a
  move reached after another move in the same tick returns RUNNING, so moves
  are {SUCCESS, RUNNING}, never "always succeeds".
* `scratchpad` and `send_signal` start at 0 and change only by `set`, so the
  values they can hold are 0 and the constants some `set` writes to them.
* Sensor entries (3..9) are arbitrary finite numbers unless the caller
  assumes the ranges of REFERENCE section 2 (`--assume-ranges`).  NaN is not
  a sensor value: `x >= x` is taken to hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..format import format_number, format_tree
from ..nodes import (
    CARRYING_FOOD,
    DENSITY,
    DETECTED_FOOD,
    RECEIVED_SIGNAL,
    SEND_SIGNAL,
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
    entry_name,
    walk,
)

# Status sets as bit masks.
S, F, R = 1, 2, 4
BIT = {Status.SUCCESS: S, Status.FAILURE: F, Status.RUNNING: R}

# REFERENCE section 2: the ranges `--assume-ranges` may rely on.
BINARY_SENSORS = (RECEIVED_SIGNAL, DETECTED_FOOD, CARRYING_FOOD)
ASSUMED_RANGES: dict[int, tuple[float, float]] = {
    **{e: (0.0, 1.0) for e in BINARY_SENSORS},
    DENSITY: (0.0, math.inf),
}
ASSUMPTIONS = (
    "received_signal, detected_food and carrying_food are 0 or 1",
    "density >= 0",
)


def assumption_text(entry: int) -> str:
    if entry in BINARY_SENSORS:
        return f"{entry_name(entry)} is 0 or 1"
    return f"{entry_name(entry)} >= 0"


@dataclass(frozen=True, slots=True)
class Info:
    """What ticking a subtree can do, over every blackboard and draw."""

    can: int  # S|F|R mask of the statuses it can return
    effect: bool  # may move, or write an entry someone observes
    writes: frozenset[int]  # entries a reachable `set` may write
    draws: bool  # contains a reachable probm

    @property
    def pure(self) -> bool:
        """Never RUNNING and no effect: removable wherever its status is irrelevant."""
        return not self.effect and not self.can & R


_FIXED = {
    Status.SUCCESS: Info(S, False, frozenset(), False),
    Status.FAILURE: Info(F, False, frozenset(), False),
}
_MOVE = Info(S | R, True, frozenset(), False)
_COMPARE = Info(S | F, False, frozenset(), False)


class Analysis:
    """Facts about one tree, and memoised `Info` for its nodes and rewrites of them.

    Built once per sweep of a rule.  Rewrites only ever remove reads, writes
    and nodes, so facts computed on the sweep's input stay sound (if less
    sharp) for the nodes the sweep builds.
    """

    def __init__(self, tree: Node):
        read: set[int] = set()
        values: dict[int, set[float]] = {w: {0.0} for w in WRITABLE}
        written: set[int] = set()
        for n in walk(tree):
            if isinstance(n, Compare):
                read.update(o.index for o in (n.left, n.right) if isinstance(o, Entry))
            elif isinstance(n, Set):
                values[n.entry].add(n.value)
                written.add(n.entry)
        self.read = frozenset(read)
        self.written = frozenset(written)
        self.values = {w: frozenset(v) for w, v in values.items()}
        self._memo: dict[int, tuple[Node, Info]] = {}

    # ---------------------------------------------------------------- entries

    def constant_value(self, entry: int) -> float | None:
        """The one value `entry` always holds, if it is writable and never changes."""
        vals = self.values.get(entry)
        if vals is not None and len(vals) == 1:
            return next(iter(vals))
        return None

    def bounds(self, operand: Entry | Const, ranges: bool = False) -> tuple[float, float]:
        """Closed interval of the values an operand can have."""
        if isinstance(operand, Const):
            return operand.value, operand.value
        vals = self.values.get(operand.index)
        if vals is not None:
            return min(vals), max(vals)
        if ranges and operand.index in ASSUMED_RANGES:
            return ASSUMED_RANGES[operand.index]
        return -math.inf, math.inf

    def decide(self, node: Compare, ranges: bool = False) -> bool | None:
        """The comparison's result if it is the same on every blackboard, else None."""
        a, b = node.left, node.right
        if isinstance(a, Entry) and a == b:
            return node.op == "ge"
        lo1, hi1 = self.bounds(a, ranges)
        lo2, hi2 = self.bounds(b, ranges)
        if hi1 < lo2:  # a < b always
            return node.op == "lt"
        if lo1 >= hi2:  # a >= b always
            return node.op == "ge"
        return None

    def set_observable(self, node: Set) -> bool:
        """Whether this write can change anything: the robot reads send_signal,
        comparisons read the entries in `read`, and a write of the entry's
        only value changes nothing."""
        if node.entry != SEND_SIGNAL and node.entry not in self.read:
            return False
        return self.values[node.entry] != frozenset((node.value,))

    def value_text(self, entry: int) -> str:
        vals = sorted(self.values[entry])
        return " and ".join(format_number(v) for v in vals) if len(vals) <= 3 else (
            ", ".join(format_number(v) for v in vals[:3]) + ", ...")

    # ------------------------------------------------------------------ nodes

    def info(self, node: Node) -> Info:
        hit = self._memo.get(id(node))
        if hit is not None and hit[0] is node:
            return hit[1]
        out = self._compute(node)
        self._memo[id(node)] = (node, out)  # keeps `node` alive, so its id stays unique
        return out

    def _compute(self, node: Node) -> Info:
        match node:
            case Fixed(result=r):
                return _FIXED[r]
            case Move():
                return _MOVE
            case Compare():
                return _COMPARE
            case Set(entry=w):
                return Info(S, self.set_observable(node), frozenset((w,)), False)
            case Seq() | Sel():
                return self._composite(node)
            case Prob():
                kids = [self.info(c) for c, ok in zip(node.children, reachable_children(node.probs)) if ok]
                return Info(_union(k.can for k in kids), any(k.effect for k in kids),
                            frozenset().union(*(k.writes for k in kids)), True)
            case Repeat(count=n, child=c):
                i = self.info(c)
                can = i.can & (F | R)
                if i.can & S:
                    can |= S | (R if n > 1 else 0)
                return Info(can, i.effect, i.writes, i.draws)
            case Decorator(result=r, child=c):
                i = self.info(c)
                can = (BIT[r] if i.can & (S | F) else 0) | (i.can & R)
                return Info(can, i.effect, i.writes, i.draws)
        raise TypeError(f"unknown node {node!r}")

    def _composite(self, node: Seq | Sel) -> Info:
        # A sequence moves on past a child only when it succeeds; a selector
        # only when it fails.  Children after one that cannot pass are never ticked.
        go, stop = (S, F) if isinstance(node, Seq) else (F, S)
        can, effect, draws, writes = 0, False, False, set()
        for c in node.children:
            i = self.info(c)
            can |= i.can & (stop | R)
            effect |= i.effect
            draws |= i.draws
            writes |= i.writes
            if not i.can & go:
                break
        else:
            can |= go
        return Info(can, effect, frozenset(writes), draws)

    def reachable_count(self, node: Seq | Sel) -> int:
        """How many leading children can ever be ticked."""
        go = S if isinstance(node, Seq) else F
        for k, c in enumerate(node.children):
            if not self.info(c).can & go:
                return k + 1
        return len(node.children)


def _union(masks) -> int:
    out = 0
    for m in masks:
        out |= m
    return out


def cumulative(probs: tuple[float, ...]) -> list[np.float32]:
    """probm's running sums, accumulated in single precision exactly as `choose` does."""
    acc, out = np.float32(0.0), []
    with np.errstate(over="ignore"):
        for p in probs:
            acc = np.float32(acc + np.float32(p))
            out.append(acc)
    return out


def reachable_children(probs: tuple[float, ...]) -> list[bool]:
    """Which children of a probm some draw can choose.

    A draw r in [0, 1) is rounded to single precision, so r32 takes every
    single value in [0, 1] -- 1.0 included (r >= 1 - 2**-25 rounds up).
    Child i is chosen for acc[i-1] <= r32 < acc[i] (the last for r32 >=
    acc[n-2]), so it is reachable iff acc[i-1] <= 1 and acc[i] > acc[i-1].
    """
    acc = [np.float32(0.0)] + cumulative(probs)
    out = [bool(acc[i] <= 1.0 and acc[i + 1] > acc[i]) for i in range(len(probs))]
    out.append(bool(acc[-1] <= 1.0))
    return out


def status_text(mask: int) -> str:
    return {S: "succeeds", F: "fails"}[mask]


def describe(node: Node, limit: int = 60) -> str:
    """A node as it reads in a tree file, shortened for messages."""
    text = format_tree(node, compact=True).rstrip("\n")
    if len(text) <= limit:
        return text
    head = text[: text.index("(") + 1] if "(" in text else text
    return head + "...)"
