"""The strongly typed DEAP primitive set, derived from the node table.

Every row of `kbt.nodes.SPECS` with `evolved=True` becomes primitives:
composites `seqm`/`selm`/`probm` with N = 2..4 children, the one-child
decorators and `repeat`, the comparisons and `set`, and the argument-less
leaves as terminals.  Scalar arguments are typed ephemeral constants with the
paper's ranges (section 3): if/set constant in [-1, 1], repeat count 1..9,
if index 1..9, set index 1..2, probm probability in [0, 1].

Tree heights here are kbt's depth (`kbt.nodes.depth`): behaviour-tree levels,
a lone leaf is 1, and the scalar arguments DEAP stores as terminal children do
not count.  That is the quantity the kilobot's stack budget limits.
"""

from __future__ import annotations

import functools
import random
from random import Random

from deap import gp

from ..nodes import SPECS, Arg, NodeSpec, f32
from ..resources import Budget

COMPOSITE_ARITIES = (2, 3, 4)
COUNT_RANGE = (1, 9)
READ_RANGE = (1, 9)
WRITE_RANGE = (1, 2)
CONST_RANGE = (-1.0, 1.0)
PROB_RANGE = (0.0, 1.0)


class _GPType(type):
    """Metaclass of the primitive set's types: a fixed hash per type.

    DEAP's `cxOnePoint` picks the crossover type with
    `random.choice(list(set_of_types))`.  A set of ordinary classes iterates in
    `id()` order, which differs from process to process, so a resumed run (or
    a second run with the same seed) would cross over differently.  With a
    fixed small hash the set's order, and so the run, is reproducible.
    """

    def __hash__(cls) -> int:
        return cls.ordinal

    def __repr__(cls) -> str:
        return cls.__name__


class BT(metaclass=_GPType):
    """A behaviour-tree node."""

    ordinal = 1


class ReadIndex(metaclass=_GPType):
    """A blackboard entry a comparison reads (1..9)."""

    ordinal = 2


class WriteIndex(metaclass=_GPType):
    """A blackboard entry `set` writes (1..2)."""

    ordinal = 3


class Constant(metaclass=_GPType):
    """An if/set constant in [-1, 1]."""

    ordinal = 4


class Count(metaclass=_GPType):
    """A repeat count 1..9."""

    ordinal = 5


class Probability(metaclass=_GPType):
    """A probm probability in [0, 1]."""

    ordinal = 6


SCALAR_TYPES = {Arg.ENTRY: ReadIndex, Arg.WRITABLE: WriteIndex, Arg.CONST: Constant,
                Arg.COUNT: Count, Arg.PROB: Probability}


# Ephemeral generators: module-level functions (DEAP warns on lambdas) drawing
# from the global `random`, which DEAP's operators use too.  Floats are rounded
# to single precision at birth, like every constant of a parsed tree, so a
# tree survives the trip to DSL text and back unchanged.
def random_constant() -> float:
    return f32(random.uniform(*CONST_RANGE))


def random_count() -> int:
    return random.randint(*COUNT_RANGE)


def random_read_index() -> int:
    return random.randint(*READ_RANGE)


def random_write_index() -> int:
    return random.randint(*WRITE_RANGE)


def random_probability() -> float:
    return f32(random.uniform(*PROB_RANGE))


EPHEMERALS = {
    ReadIndex: ("read_index", random_read_index, READ_RANGE),
    WriteIndex: ("write_index", random_write_index, WRITE_RANGE),
    Constant: ("constant", random_constant, CONST_RANGE),
    Count: ("count", random_count, COUNT_RANGE),
    Probability: ("probability", random_probability, PROB_RANGE),
}


def primitive_names(spec: NodeSpec) -> list[str]:
    """The DEAP names one table row gives: `seqm2..4` for composites, else the row's name."""
    if spec.variadic:
        return [f"{spec.name}{n}" for n in COMPOSITE_ARITIES]
    return [spec.name]


def _arg_types(spec: NodeSpec, name: str) -> list[type]:
    if spec.variadic:
        n = int(name[len(spec.name):])
        scalars = [SCALAR_TYPES[spec.params[0]]] * (n - 1) if spec.params else []
        return scalars + [BT] * n
    return [SCALAR_TYPES[a] for a in spec.params] + [BT] * spec.n_children


def _no_compile(*args):
    raise RuntimeError("kbt converts trees directly (kbt.evolve.convert); never gp.compile")


@functools.cache
def primitive_set() -> gp.PrimitiveSetTyped:
    """The primitive set (built once per process; DEAP objects are shared by all trees)."""
    pset = gp.PrimitiveSetTyped("kbt", [], BT)
    for spec in SPECS:
        if not spec.evolved:
            continue
        for name in primitive_names(spec):
            args = _arg_types(spec, name)
            if args:
                pset.addPrimitive(_no_compile, args, BT, name=name)
            else:
                pset.addTerminal(name, BT, name=name)
    for type_, (name, func, _) in EPHEMERALS.items():
        pset.addEphemeralConstant(name, func, type_)
    return pset


def ephemeral(type_: type, value: float) -> gp.Terminal:
    """The ephemeral terminal of `type_` holding `value`, without drawing a random number."""
    name, _, (lo, hi) = EPHEMERALS[type_]
    if not lo <= value <= hi:
        raise ValueError(f"{name} {value} is outside the primitive set's range {lo}..{hi}")
    cls = primitive_set().mapping[name]
    term = object.__new__(cls)  # cls() would draw a value from `random`
    term.value = value
    return term


@functools.cache
def _bt_choices() -> tuple[tuple, tuple]:
    """(leaves, inner nodes) of type BT: leaves have no BT child."""
    pset = primitive_set()
    prims = pset.primitives[BT]
    leaves = tuple(pset.terminals[BT]) + tuple(p for p in prims if BT not in p.args)
    inner = tuple(p for p in prims if BT in p.args)
    return leaves, inner


class TreeBudgetError(ValueError):
    """Random trees of the asked depths do not fit the kilobot's tree budget."""


# No tree of more nodes fits the kilobot's tree memory: every node takes at
# least 2 bytes (REFERENCE section 6), so such a tree has r_usage > 1 and
# fitness 0.  Generating one is wasted work and, for deep bounds, unbounded
# (4**20 nodes at 20 full levels), so the generator gives up at this size.
MAX_NODES = Budget().tree_bytes // 2
ATTEMPTS = 100  # fresh tries before a generator's depth bounds are declared unworkable


class _TooBig(Exception):
    pass


def generate(pset: gp.PrimitiveSetTyped, min_: int, max_: int, type_: type | None = None,
             full: bool = False) -> list:
    """A random expression of `type_` with min_..max_ BT levels (DEAP's `generate`, typed for kbt).

    DEAP's own generators count scalar arguments as levels and, in full mode,
    ask for a primitive returning a scalar type, which does not exist.  Here a
    scalar position always takes its ephemeral; a BT position takes a leaf
    (a terminal, a comparison or a set) at the last level, an inner node
    below `min_` (and always, for `full`), otherwise a leaf with the
    probability that a uniform pick among all BT nodes is one.

    A tree growing past MAX_NODES behaviour-tree nodes is abandoned and a new
    one drawn; after ATTEMPTS abandoned trees in a row, TreeBudgetError.  No
    tree of at most 5 levels (the paper's bounds) can reach MAX_NODES, so for
    those the draws are exactly those of the unbounded generator.
    """
    for _ in range(ATTEMPTS):
        try:
            return _generate(pset, min_, max_, type_, full)
        except _TooBig:
            continue
    raise TreeBudgetError(f"random trees of {min_}..{max_} levels do not fit the kilobot's tree memory "
                          f"(at most {MAX_NODES} nodes): {ATTEMPTS} tries in a row grew past it; "
                          "lower the minimum depth")


def _generate(pset, min_: int, max_: int, type_, full: bool) -> list:
    if type_ is None:
        type_ = pset.ret
    if type_ is not BT:
        return [pset.mapping[EPHEMERALS[type_][0]]()]
    leaves, inner = _bt_choices()
    leaf_ratio = len(leaves) / (len(leaves) + len(inner))
    height = random.randint(min_, max_)
    expr: list = []
    stack = [(1, BT)]
    nodes = 0
    while stack:
        level, t = stack.pop()
        if t is not BT:
            expr.append(pset.mapping[EPHEMERALS[t][0]]())
            continue
        nodes += 1
        if nodes > MAX_NODES:
            raise _TooBig
        if level >= height:
            node = random.choice(leaves)
        elif full or level < min_:
            node = random.choice(inner)
        else:
            node = random.choice(leaves if random.random() < leaf_ratio else inner)
        expr.append(node)
        for arg in reversed(getattr(node, "args", ())):
            stack.append((level + 1, arg))
    return expr


def probe_generators(v) -> None:
    """Raise TreeBudgetError now if `v`'s initial or subtree depth bounds cannot give trees in budget.

    Draws from a private stream (kbt/evolve/streams.py), so a run that passes
    the probe is the run it would have been without it.
    """
    from .streams import drawing_from

    with drawing_from(Random(0)):
        for name, lo, hi in (("--init-min-depth/--init-max-depth", v.init_min_depth, v.init_max_depth),
                             ("--subtree-min-depth/--subtree-max-depth", v.subtree_min_depth,
                              v.subtree_max_depth)):
            if hi <= 5:
                continue  # cannot reach MAX_NODES (see `generate`)
            try:
                for full in (False, True):
                    for _ in range(3):
                        generate(primitive_set(), lo, hi, full=full and name.startswith("--init"))
            except TreeBudgetError as err:
                raise TreeBudgetError(f"{name} {lo}..{hi}: {err}") from None


def gen_grow(pset: gp.PrimitiveSetTyped, min_: int, max_: int, type_: type | None = None) -> list:
    return generate(pset, min_, max_, type_, full=False)


def gen_full(pset: gp.PrimitiveSetTyped, min_: int, max_: int, type_: type | None = None) -> list:
    return generate(pset, min_, max_, type_, full=True)


def gen_half_and_half(pset: gp.PrimitiveSetTyped, min_: int, max_: int, type_: type | None = None) -> list:
    return random.choice((gen_grow, gen_full))(pset, min_, max_, type_)


def bt_depth(expr) -> int:
    """kbt depth of a DEAP expression: BT levels only, a lone leaf is 1."""
    best, stack = 0, [1]
    for node in expr:
        level = stack.pop()
        if node.ret is BT:
            best = max(best, level)
        stack.extend([level + 1] * node.arity)
    return best


def bt_size(expr) -> int:
    """Number of behaviour-tree nodes (scalar arguments are not nodes)."""
    return sum(1 for node in expr if node.ret is BT)
