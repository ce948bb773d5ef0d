"""DEAP expressions <-> kbt nodes, directly (no eval, no gp.compile).

DEAP stores a tree as a pre-order list: a primitive is followed by its
arguments, scalars first, then children, exactly the DSL's argument order.
`to_node` folds that list from the end with a value stack; `from_node` walks
a kbt tree in pre-order.  `text_of` gives the canonical compact DSL text: the
form trees take in checkpoints, in the fitness cache and on their way to
workers.
"""

from __future__ import annotations

from deap import gp

from ..format import format_tree
from ..nodes import (
    SPEC_BY_NAME,
    Compare,
    Const,
    Decorator,
    Entry,
    Node,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    make_leaf,
    node_name,
    spec_of,
    tag_probms,
)
from ..parse import parse_tree
from .pset import BT, SCALAR_TYPES, ephemeral, primitive_set


class NotInPrimitiveSet(ValueError):
    """A kbt tree that evolution cannot represent (seqm8, iflt(0, x), repeat(20, ..), ...)."""


def _build(name: str, args: list) -> Node:
    """The kbt node for DEAP primitive `name` applied to `args` (scalars, then children)."""
    spec = SPEC_BY_NAME[name.rstrip("0123456789")]
    base = spec.name
    if base in ("seqm", "selm"):
        return (Seq if base == "seqm" else Sel)(tuple(args))
    if base == "probm":
        n = (len(args) + 1) // 2
        return Prob(tuple(args[: n - 1]), tuple(args[n - 1:]))
    if base == "repeat":
        return Repeat(args[0], args[1])
    if base in ("successd", "failured"):
        return Decorator(Status.SUCCESS if base == "successd" else Status.FAILURE, args[0])
    if base == "set":
        return Set(args[0], args[1])
    if base in ("ifltvar", "ifgevar", "ifltcon", "ifgecon"):
        right = Entry(args[1]) if base.endswith("var") else Const(args[1])
        return Compare(base[2:4], Entry(args[0]), right)
    raise KeyError(f"no kbt node for primitive {name!r}")


def to_node(expr) -> Node:
    """The kbt tree of a DEAP expression, probm nodes tagged in pre-order."""
    stack: list = []
    for item in reversed(expr):
        if isinstance(item, gp.Primitive):
            args = stack[-1: -item.arity - 1: -1]
            del stack[-item.arity:]
            stack.append(_build(item.name, args))
        elif item.ret is BT:
            stack.append(make_leaf(item.name))
        else:
            stack.append(item.value)
    (root,) = stack
    return tag_probms(root)


def _scalars(node: Node) -> list[tuple[type, int | float]]:
    match node:
        case Prob(probs=probs):
            return [(SCALAR_TYPES[spec_of(node).params[0]], p) for p in probs]
        case Repeat(count=c):
            return [(SCALAR_TYPES[spec_of(node).params[0]], c)]
        case Set(entry=w, value=k):
            kinds = spec_of(node).params
            return [(SCALAR_TYPES[kinds[0]], w), (SCALAR_TYPES[kinds[1]], k)]
        case Compare(left=a, right=b):
            kinds = spec_of(node).params
            if not isinstance(a, Entry):
                raise NotInPrimitiveSet(f"{node_name(node)} with a constant on the left")
            vals = [a.index, b.index if isinstance(b, Entry) else b.value]
            return [(SCALAR_TYPES[k], v) for k, v in zip(kinds, vals)]
    return []


def from_node(node: Node) -> list:
    """The DEAP expression (a list for `PrimitiveTree`) of a kbt tree.

    Raises `NotInPrimitiveSet` for nodes or values outside the paper's
    primitive set.
    """
    pset = primitive_set()
    out: list = []
    stack = [node]
    while stack:
        n = stack.pop()
        name = node_name(n)
        prim = pset.mapping.get(name)
        if prim is None or not spec_of(n).evolved:
            raise NotInPrimitiveSet(f"{name} is not in the evolved primitive set")
        out.append(prim)
        for type_, value in _scalars(n):
            try:
                out.append(ephemeral(type_, value))
            except ValueError as err:
                raise NotInPrimitiveSet(f"{name}: {err}") from None
        stack.extend(reversed(n.children))
    return out


def text_of(expr) -> str:
    """Canonical compact DSL text of a DEAP expression (no trailing newline)."""
    return format_tree(to_node(expr), compact=True).rstrip("\n")


def from_text(text: str, source: str = "<checkpoint>") -> list:
    """The DEAP expression of a DSL text (parsed and validated by kbt's parser)."""
    return from_node(parse_tree(text, source))
