"""kbt size as a library: a read-only analysis returning a report object.

The figures come from the one resource model (`kbt.resources`); the report
adds what a user needs to act on them: whether the tree is within a usage
limit, which budget binds, and where the bytes are (the largest disjoint
subtrees).
"""

from __future__ import annotations

from dataclasses import dataclass

from .format import format_tree
from .nodes import Node, count_nodes, node_name, tree_bytes
from .resources import DEFAULT_BUDGET, DERATE_FROM, Budget, Resources, resources


@dataclass(frozen=True)
class Subtree:
    """A subtree and its share of the image."""

    path: tuple[int, ...]  # 0-based child indices from the root
    name: str  # node name, e.g. seqm3
    nodes: int
    bytes: int
    share: float  # of the whole tree's bytes
    text: str  # canonical compact text

    @property
    def where(self) -> str:
        """1-based dotted child path: '2.1' is the root's second child's first child."""
        return ".".join(str(i + 1) for i in self.path) or "root"

    def as_dict(self) -> dict:
        return {"path": self.where, "node": self.name, "nodes": self.nodes, "bytes": self.bytes,
                "share": self.share, "text": self.text}


@dataclass(frozen=True)
class SizeReport:
    source: str
    resources: Resources
    budget: Budget
    max_usage: float
    largest: tuple[Subtree, ...]

    @property
    def ok(self) -> bool:
        """Within the usage limit (r_usage <= max_usage)."""
        return self.resources.r_usage <= self.max_usage

    @property
    def binding(self) -> str:
        """Which budget sets r_usage: 'tree' (bytes) or 'stack' (depth)."""
        r, b = self.resources, self.budget
        return "tree" if r.tr_size / b.tree_bytes >= r.tr_stack / b.stack_bytes else "stack"

    def as_dict(self) -> dict:
        return {"file": self.source, **self.resources.as_dict(), "binding": self.binding,
                "max_usage": self.max_usage, "ok": self.ok, "budget": self.budget.as_dict(),
                "largest": [s.as_dict() for s in self.largest]}


def size_report(tree: Node, source: str = "<tree>", budget: Budget = DEFAULT_BUDGET,
                max_usage: float = DERATE_FROM, top: int = 3) -> SizeReport:
    """The report for one tree; `top` largest disjoint subtrees below the root."""
    return SizeReport(source, resources(tree, budget), budget, max_usage, largest_subtrees(tree, top))


def largest_subtrees(tree: Node, top: int = 3) -> tuple[Subtree, ...]:
    """The `top` largest subtrees below the root, no one inside another.

    Taken greedily by bytes: a parent is always larger than its children, so
    the heaviest branches come first and their parts are not listed again.
    """
    total_bytes = tree_bytes(tree)
    candidates: list[tuple[int, tuple[int, ...], Node]] = []
    stack: list[tuple[Node, tuple[int, ...]]] = [(c, (i,)) for i, c in enumerate(tree.children)]
    while stack:
        node, path = stack.pop()
        candidates.append((tree_bytes(node), path, node))
        stack.extend((c, path + (i,)) for i, c in enumerate(node.children))
    candidates.sort(key=lambda c: (-c[0], c[1]))
    chosen: list[Subtree] = []
    for size, path, node in candidates:
        if len(chosen) >= top:
            break
        if any(path[: len(s.path)] == s.path for s in chosen):
            continue
        chosen.append(Subtree(path, node_name(node), count_nodes(node), size, size / total_bytes,
                              format_tree(node, compact=True).rstrip("\n")))
    return tuple(chosen)
