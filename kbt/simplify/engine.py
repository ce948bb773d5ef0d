"""Applying rules: one bottom-up sweep per rule, with provenance for --explain.

A rule is a local rewrite: given a node (whose children are already
rewritten) and the sweep's `Analysis`, return a `Change` or None.  `Rule`
wraps it into a pure function `tree -> tree` that returns its input object
unchanged when nothing applies, so fixed points are cheap identity checks.

Nodes are frozen values without positions, so provenance travels beside the
tree: an `Origin` tree of the same shape holds, for every node, the
pre-order index of the node of the *original* tree it came from.  A rewrite
reuses subtrees of the node it rewrites; those keep their origins (matched by
object identity within that node), and new nodes take the rewritten node's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from ..nodes import Fixed, Node, Seq, Status, with_children
from .analysis import Analysis


class Origin(NamedTuple):
    index: int  # pre-order index in the original tree
    kids: tuple[Origin, ...]


@dataclass(frozen=True)
class Change:
    new: Node
    reason: str
    at: tuple[int, ...] = ()  # path, from the rewritten node, of the node the reason is about


@dataclass(frozen=True)
class Rewrite:
    """One entry of --explain: which rule, where, and why."""

    rule: str
    node: int  # pre-order index, in the original tree, of the node touched
    reason: str
    line: int | None = None
    column: int | None = None

    def as_dict(self) -> dict:
        return {"rule": self.rule, "line": self.line, "column": self.column,
                "node": self.node, "reason": self.reason}


LocalRewrite = Callable[[Node, Analysis], "Change | None"]

# A rewrite at one node may enable another there (e.g. one flatten per inner
# sequence); every rule strictly shrinks the node, so this bound is never hit
# by a valid tree -- it only guards against a rule that would loop.
_MAX_AT_ONE_NODE = 10_000


@dataclass(frozen=True)
class Rule:
    """A named rewrite; calling it is the pure function `tree -> tree`."""

    name: str
    rewrite: LocalRewrite
    doc: str
    assume_ranges: bool = False  # the rule relies on REFERENCE section 2's sensor ranges

    def __call__(self, tree: Node) -> Node:
        return self.apply(tree, origin_of(tree), [])[0]

    def apply(self, tree: Node, origin: Origin, log: list[Rewrite]) -> tuple[Node, Origin]:
        analysis = Analysis(tree)
        return self._visit(tree, origin, analysis, log)

    def _visit(self, node: Node, origin: Origin, an: Analysis, log: list[Rewrite]) -> tuple[Node, Origin]:
        kids = node.children
        if kids:
            pairs = [self._visit(k, o, an, log) for k, o in zip(kids, origin.kids)]
            if any(new is not old for (new, _), old in zip(pairs, kids)):
                node = with_children(node, tuple(p[0] for p in pairs))
                origin = Origin(origin.index, tuple(p[1] for p in pairs))
        for _ in range(_MAX_AT_ONE_NODE):
            change = self.rewrite(node, an)
            if change is None:
                break
            log.append(Rewrite(self.name, origin_at(origin, change.at).index, change.reason))
            origin = remap(node, origin, change.new)
            node = change.new
        return node, origin


def origin_of(tree: Node) -> Origin:
    """Each node its own origin: pre-order indices, as `walk` and the parser count."""
    counter = iter(range(1 << 40))

    def build(n: Node) -> Origin:
        me = next(counter)
        return Origin(me, tuple(build(c) for c in n.children))

    return build(tree)


def origin_at(origin: Origin, path: tuple[int, ...]) -> Origin:
    for i in path:
        origin = origin.kids[i]
    return origin


def remap(old: Node, old_origin: Origin, new: Node) -> Origin:
    table: dict[int, Origin] = {}
    stack = [(old, old_origin)]
    while stack:
        n, o = stack.pop()
        table.setdefault(id(n), o)
        stack.extend(zip(n.children, o.kids))

    def build(n: Node) -> Origin:
        hit = table.get(id(n))
        if hit is not None:
            return hit
        return Origin(old_origin.index, tuple(build(c) for c in n.children))

    return build(new)  # `old` is alive throughout, so no new object shares an id with it


def rebuild(node: Node, kids: tuple[Node, ...]) -> Node:
    """`node` with new children, collapsing the degenerate cases.

    A composite with one child behaves exactly as that child (its memory
    only ever points at child 0); a sequence left with no children (all
    removed as always-succeeding no-ops) succeeds at once, a selector fails.
    """
    if len(kids) == 1:
        return kids[0]
    if not kids:
        return Fixed(Status.SUCCESS if isinstance(node, Seq) else Status.FAILURE)
    return with_children(node, kids)


def collapse_note(node: Node, kids: tuple[Node, ...]) -> str:
    """The tail of a reason when `rebuild` collapses the node."""
    from ..nodes import node_name

    if len(kids) == 1:
        return f"; {node_name(node)} is left with one child, which replaces it"
    if not kids:
        fixed = "successl()" if isinstance(node, Seq) else "failurel()"
        return f"; {node_name(node)} is left with no children: {fixed}"
    return ""
