"""Behaviour-tree nodes, the blackboard, and the node table.

Nodes are frozen dataclasses: equality and hashing come for free, a rewrite
builds a new node, and golden tests compare trees directly.  Everything that
depends on the node set (validation, formatting, size model, DEAP primitive
set, C encoder) reads the one table `SPECS` below, so adding a node is one row.

Floating-point decision (see README, "Numbers"): every constant and every
probability is rounded to IEEE-754 single precision when a node is built,
blackboard values are single precision, and comparisons compare those values
exactly.  The kilobot's floats are 32-bit; rounding once at the edges makes the
Python interpreter, the simulator and the C runtime agree on every comparison,
ties included.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import field

from .fastclass import dataclass


class Status(enum.IntEnum):
    SUCCESS = 0
    FAILURE = 1
    RUNNING = 2


_F32 = struct.Struct("<f")


def f32(x: float) -> float:
    """Round a Python float to the nearest single-precision value (ties to even, as C's cast).

    Beyond the largest float32 the result is +-inf.  (Plain Python, not numpy: commands that
    only read and write trees start without importing numpy.)
    """
    x = float(x)
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except OverflowError:  # rounds beyond the largest float32
        return math.copysign(math.inf, x)


# --------------------------------------------------------------------------
# The blackboard (REFERENCE section 2)


@dataclass(frozen=True)
class EntrySpec:
    """One blackboard entry: its index, name, whether `set` may write it, and other names it is read by."""

    index: int
    name: str
    writable: bool  # by `set`
    aliases: tuple[str, ...] = ()


ENTRIES: tuple[EntrySpec, ...] = (
    EntrySpec(0, "motors", False),
    EntrySpec(1, "scratchpad", True),
    EntrySpec(2, "send_signal", True),
    EntrySpec(3, "received_signal", False),
    EntrySpec(4, "detected_food", False),
    EntrySpec(5, "carrying_food", False),
    EntrySpec(6, "density", False),
    EntrySpec(7, "delta_density", False, ("Δdensity",)),
    EntrySpec(8, "delta_dist_food", False, ("Δdist_food",)),
    EntrySpec(9, "delta_dist_nest", False, ("Δdist_nest",)),
)
N_ENTRIES = len(ENTRIES)
MOTORS, SCRATCHPAD, SEND_SIGNAL = 0, 1, 2
RECEIVED_SIGNAL, DETECTED_FOOD, CARRYING_FOOD = 3, 4, 5
DENSITY, DELTA_DENSITY, DELTA_DIST_FOOD, DELTA_DIST_NEST = 6, 7, 8, 9
WRITABLE = tuple(e.index for e in ENTRIES if e.writable)
SENSOR_ENTRIES = tuple(range(3, N_ENTRIES))  # computed by the robot every tick

ENTRY_BY_NAME: dict[str, int] = {}
for _e in ENTRIES:
    ENTRY_BY_NAME[_e.name] = _e.index
    for _a in _e.aliases:
        ENTRY_BY_NAME[_a] = _e.index


def entry_name(index: int) -> str:
    return ENTRIES[index].name


# Motor codes written to `motors` by the move nodes.
MOTOR_OFF, MOTOR_LEFT, MOTOR_RIGHT, MOTOR_FORWARD = 0, 1, 2, 3

# --------------------------------------------------------------------------
# Nodes


class Node:
    """Base class of every behaviour-tree node."""

    __slots__ = ()

    @property
    def children(self) -> tuple[Node, ...]:
        return ()


@dataclass(frozen=True, slots=True)
class Entry:
    """A blackboard entry used as a comparison operand."""

    index: int


@dataclass(frozen=True, slots=True)
class Const:
    """A constant comparison operand (single precision)."""

    value: float


Operand = Entry | Const


@dataclass(frozen=True, slots=True)
class Seq(Node):
    """seqmN: sequence with memory."""

    children: tuple[Node, ...]


@dataclass(frozen=True, slots=True)
class Sel(Node):
    """selmN: selector with memory."""

    children: tuple[Node, ...]


@dataclass(frozen=True, slots=True)
class Prob(Node):
    """probmN: N-1 unnormalised probabilities, then N children.

    `tag` names this node's stream of random draws.  It takes no part in
    equality: two probm nodes with the same shape are the same node.  Trees
    from the parser are tagged by the node's position among the tree's probm
    nodes (pre-order); rewrites keep the tag, so a simplified tree draws from
    the same streams as its original.
    """

    probs: tuple[float, ...]
    children: tuple[Node, ...]
    tag: int | None = field(default=None, compare=False, hash=False, repr=False)


@dataclass(frozen=True, slots=True)
class Repeat(Node):
    """repeat(I, child): tick the child until it has succeeded `count` times."""

    count: int
    child: Node

    @property
    def children(self) -> tuple[Node, ...]:
        return (self.child,)


@dataclass(frozen=True, slots=True)
class Decorator(Node):
    """successd / failured: the child's status unless RUNNING becomes `result`."""

    result: Status
    child: Node

    @property
    def children(self) -> tuple[Node, ...]:
        return (self.child,)


@dataclass(frozen=True, slots=True)
class Fixed(Node):
    """successl / failurel: a leaf that always returns `result`."""

    result: Status


@dataclass(frozen=True, slots=True)
class Move(Node):
    """mf / ml / mr: write `motor` to `motors` unless a move already did this tick."""

    motor: int


@dataclass(frozen=True, slots=True)
class Compare(Node):
    """iflt / ifge: SUCCESS if `left < right` (op 'lt') or `left >= right` (op 'ge')."""

    op: str
    left: Operand
    right: Operand


@dataclass(frozen=True, slots=True)
class Set(Node):
    """set(w, k): bb[w] = k, SUCCESS."""

    entry: int
    value: float


COMPOSITES = (Seq, Sel, Prob)

# --------------------------------------------------------------------------
# The node table


class Arg(enum.Enum):
    """Kinds of scalar argument a node takes before its children."""

    ENTRY = "blackboard entry"
    WRITABLE = "writable blackboard entry"
    CONST = "constant"
    OPERAND = "entry or constant"
    COUNT = "repeat count"
    PROB = "probability"


# Deeper trees are refused rather than risk Python's recursion limit; the
# kilobot's own stack budget allows about 31 levels.
MAX_DEPTH = 200
MAX_ARITY = 63  # composites: the C encoding keeps N in 6 bits of the type byte
MAX_REPEAT = 255
ENTRY_BYTES, CONST_BYTES, CHILD_BYTES = 1, 4, 2  # AVR: indices, floats, pointers


@dataclass(frozen=True)
class NodeSpec:
    """One row of the node table.

    `params` are the scalar arguments written before the children.  For
    composites (`variadic`) the children count N >= 2 is part of the name
    (`seqm3`); probm takes N-1 probabilities.  `size` gives the node's bytes
    in the kilobot's memory image (REFERENCE section 6), `code` its type byte.
    """

    name: str
    params: tuple[Arg, ...]
    n_children: int  # fixed children count; for variadic rows, ignored
    code: int
    size: Callable[[Node], int]
    variadic: bool = False
    evolved: bool = True  # part of the paper's primitive set
    doc: str = ""


def _composite_size(n: Node) -> int:
    return 3 + CHILD_BYTES * len(n.children)


def _prob_size(n: Node) -> int:
    return 3 + CONST_BYTES * (len(n.children) - 1) + CHILD_BYTES * len(n.children)


def _operand_bytes(o: Operand) -> int:
    return ENTRY_BYTES if isinstance(o, Entry) else CONST_BYTES


def _compare_size(n: Node) -> int:
    assert isinstance(n, Compare)
    return 2 + _operand_bytes(n.left) + _operand_bytes(n.right)


def _const(k: int) -> Callable[[Node], int]:
    return lambda n: k


SPECS: tuple[NodeSpec, ...] = (
    NodeSpec("seqm", (), 0, 0x40, _composite_size, variadic=True,
             doc="sequence with memory: tick children in turn until one fails"),
    NodeSpec("selm", (), 0, 0x80, _composite_size, variadic=True,
             doc="selector with memory: tick children in turn until one succeeds"),
    NodeSpec("probm", (Arg.PROB,), 0, 0xC0, _prob_size, variadic=True,
             doc="tick one child chosen at random (N-1 unnormalised probabilities)"),
    NodeSpec("repeat", (Arg.COUNT,), 1, 0x01, _const(6),
             doc="tick the child until it has succeeded I times, one tick each"),
    NodeSpec("successd", (), 1, 0x02, _const(4), doc="SUCCESS unless the child runs"),
    NodeSpec("failured", (), 1, 0x03, _const(4), doc="FAILURE unless the child runs"),
    NodeSpec("successl", (), 0, 0x04, _const(2), doc="always SUCCESS"),
    NodeSpec("failurel", (), 0, 0x05, _const(2), doc="always FAILURE"),
    NodeSpec("mf", (), 0, 0x06, _const(2), doc="move forward for one control step"),
    NodeSpec("ml", (), 0, 0x07, _const(2), doc="turn left for one control step"),
    NodeSpec("mr", (), 0, 0x08, _const(2), doc="turn right for one control step"),
    NodeSpec("set", (Arg.WRITABLE, Arg.CONST), 0, 0x09, _const(7),
             doc="write a constant to scratchpad or send_signal"),
    # Comparisons: one node, four operand layouts per operator.  The first two
    # of each operator are the paper's primitives; the generic forms (a
    # constant on the left) come from the paper's simplified notation.
    NodeSpec("ifltvar", (Arg.ENTRY, Arg.ENTRY), 0, 0x10, _compare_size,
             doc="SUCCESS if entry < entry"),
    NodeSpec("ifltcon", (Arg.ENTRY, Arg.CONST), 0, 0x11, _compare_size,
             doc="SUCCESS if entry < constant"),
    NodeSpec("iflt", (Arg.OPERAND, Arg.OPERAND), 0, 0x12, _compare_size, evolved=False,
             doc="SUCCESS if a < b, each an entry or a constant"),
    NodeSpec("ifgevar", (Arg.ENTRY, Arg.ENTRY), 0, 0x14, _compare_size,
             doc="SUCCESS if entry >= entry"),
    NodeSpec("ifgecon", (Arg.ENTRY, Arg.CONST), 0, 0x15, _compare_size,
             doc="SUCCESS if entry >= constant"),
    NodeSpec("ifge", (Arg.OPERAND, Arg.OPERAND), 0, 0x16, _compare_size, evolved=False,
             doc="SUCCESS if a >= b, each an entry or a constant"),
)
SPEC_BY_NAME: dict[str, NodeSpec] = {s.name: s for s in SPECS}

_MOVE_NAMES = {MOTOR_FORWARD: "mf", MOTOR_LEFT: "ml", MOTOR_RIGHT: "mr"}
_MOVE_BY_NAME = {v: k for k, v in _MOVE_NAMES.items()}


def compare_code(node: Compare) -> int:
    """Type byte of a comparison: operator base + operand layout.

    Layout bits: 0 entry/entry, 1 entry/const, 2 const/entry, 3 const/const.
    """
    base = 0x10 if node.op == "lt" else 0x14
    return base + 2 * isinstance(node.left, Const) + isinstance(node.right, Const)


def spec_of(node: Node) -> NodeSpec:
    """The table row that describes `node` (comparisons: the most specific form)."""
    return SPEC_BY_NAME[node_name(node, suffix=False)]


def node_name(node: Node, suffix: bool = True) -> str:
    """Canonical DSL name: `seqm3`, `ifgecon`, `ifge`, `mf`, ..."""
    match node:
        case Seq():
            base = "seqm"
        case Sel():
            base = "selm"
        case Prob():
            base = "probm"
        case Repeat():
            return "repeat"
        case Decorator(result=r):
            return "successd" if r == Status.SUCCESS else "failured"
        case Fixed(result=r):
            return "successl" if r == Status.SUCCESS else "failurel"
        case Move(motor=m):
            return _MOVE_NAMES[m]
        case Set():
            return "set"
        case Compare(op=op, left=a, right=b):
            if isinstance(a, Entry):
                return f"if{op}" + ("var" if isinstance(b, Entry) else "con")
            return f"if{op}"
        case _:
            raise TypeError(f"not a behaviour-tree node: {node!r}")
    return f"{base}{len(node.children)}" if suffix else base


def make_leaf(name: str) -> Node:
    """The node for a childless, argument-less name (`mf`, `successl`, ...)."""
    if name in _MOVE_BY_NAME:
        return Move(_MOVE_BY_NAME[name])
    if name == "successl":
        return Fixed(Status.SUCCESS)
    if name == "failurel":
        return Fixed(Status.FAILURE)
    raise KeyError(name)


def with_children(node: Node, children: tuple[Node, ...]) -> Node:
    """A copy of `node` with new children (same count for fixed-arity nodes)."""
    match node:
        case Seq():
            return Seq(children)
        case Sel():
            return Sel(children)
        case Prob(probs=p, tag=t):
            return Prob(p, children, tag=t)
        case Repeat(count=c):
            (child,) = children
            return Repeat(c, child)
        case Decorator(result=r):
            (child,) = children
            return Decorator(r, child)
        case _:
            if children:
                raise ValueError(f"{node_name(node)} takes no children")
            return node


# --------------------------------------------------------------------------
# Walking trees


def walk(node: Node) -> Iterator[Node]:
    """All nodes, pre-order."""
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        stack.extend(reversed(n.children))


def count_nodes(node: Node) -> int:
    return sum(1 for _ in walk(node))


def depth(node: Node) -> int:
    """Levels of the tree: a single leaf has depth 1."""
    best, stack = 0, [(node, 1)]
    while stack:
        n, d = stack.pop()
        best = max(best, d)
        stack.extend((c, d + 1) for c in n.children)
    return best


def tree_bytes(node: Node) -> int:
    """tr_size: bytes of the tree's memory image on the kilobot."""
    return sum(spec_of(n).size(n) for n in walk(node))


def tag_probms(node: Node) -> Node:
    """Number the probm nodes 0, 1, ... in pre-order (their draw streams)."""
    return _tag_preorder(node, iter(range(1 << 30)))


def _tag_preorder(node: Node, counter: Iterator[int]) -> Node:
    if isinstance(node, Prob):
        tag = next(counter)
        return Prob(node.probs, tuple(_tag_preorder(c, counter) for c in node.children), tag=tag)
    if node.children:
        return with_children(node, tuple(_tag_preorder(c, counter) for c in node.children))
    return node


def written_entries(node: Node) -> frozenset[int]:
    """Entries some `set` in the tree can write."""
    return frozenset(n.entry for n in walk(node) if isinstance(n, Set))


def read_entries(node: Node) -> frozenset[int]:
    """Entries some comparison in the tree reads."""
    out: set[int] = set()
    for n in walk(node):
        if isinstance(n, Compare):
            out.update(o.index for o in (n.left, n.right) if isinstance(o, Entry))
    return frozenset(out)
