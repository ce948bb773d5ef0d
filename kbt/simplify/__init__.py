"""kbt simplify: automatic, behaviour-preserving pruning of behaviour trees.

The guarantee, against the reference interpreter (kbt/interp.py): for every
tree t, `simplify(t)` produces the same `motors`, the same `send_signal` and
the same root status as t on every tick, for any sequence of sensor inputs
(entries 3..9, finite numbers) and any probm draws.  Draws are per probm
node: each probm keeps its `Prob.tag`, so feed both trees draws keyed by tag
and a removed probm's stream is simply no longer read -- nobody else's
draws shift.  `scratchpad` is internal: only its effect on the above counts.
With `assume_ranges=True` the guarantee holds for inputs inside REFERENCE
section 2's ranges (received_signal, detected_food, carrying_food in {0, 1};
density >= 0).

Also: simplify(simplify(t)) == simplify(t), and the result is never larger
than t in bytes (`tree_bytes`) or depth.

Like sqlglot's optimizer: one small module per rule, each a pure function
`tree -> tree` returning its input unchanged when it does not apply, listed
in order in `RULES` and folded until nothing changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..nodes import Node, Prob, count_nodes, depth, tree_bytes, walk, with_children
from .analysis import ASSUMPTIONS
from .constant_entries import constant_entries
from .constant_status import constant_status
from .dead_conditions import dead_conditions
from .dead_sets import dead_sets
from .decorators import decorators
from .engine import Rewrite, Rule, origin_of
from .flatten import flatten
from .known_conditions import known_conditions
from .positions import node_positions
from .probm import probm
from .prune import prune
from .repeats import repeats
from .size_guard import fit
from .static_compares import assumed_ranges, static_compares

# Order matters only for which reasons --explain gives first: constants and
# decided comparisons first, so the structural rules see successl/failurel.
RULES: tuple[Rule, ...] = (
    constant_entries,
    static_compares,
    known_conditions,
    dead_sets,
    decorators,
    repeats,
    probm,
    constant_status,
    prune,
    dead_conditions,
    flatten,
)
RANGE_RULES: tuple[Rule, ...] = (assumed_ranges,)

__all__ = [
    "RANGE_RULES",
    "RULES",
    "Explanation",
    "Rewrite",
    "Rule",
    "Size",
    "explain",
    "explain_text",
    "node_positions",
    "rules",
    "simplify",
]


def rules(assume_ranges: bool = False) -> tuple[Rule, ...]:
    """The rules in order; the assumed-range rule right after the exact comparisons."""
    if not assume_ranges:
        return RULES
    k = RULES.index(static_compares) + 1
    return RULES[:k] + RANGE_RULES + RULES[k:]


@dataclass(frozen=True)
class Size:
    nodes: int
    bytes: int
    depth: int

    @classmethod
    def of(cls, tree: Node) -> Size:
        return cls(count_nodes(tree), tree_bytes(tree), depth(tree))

    def __str__(self) -> str:
        return f"{self.nodes} node{'s' * (self.nodes != 1)}, {self.bytes} bytes, depth {self.depth}"

    def as_dict(self) -> dict:
        return {"nodes": self.nodes, "bytes": self.bytes, "depth": self.depth}


@dataclass(frozen=True)
class Explanation:
    tree: Node
    rewrites: list[Rewrite]
    before: Size
    after: Size
    assumptions: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict:
        return {"before": self.before.as_dict(), "after": self.after.as_dict(),
                "assumptions": list(self.assumptions),
                "rewrites": [r.as_dict() for r in self.rewrites]}


def simplify(tree: Node, assume_ranges: bool = False) -> Node:
    """The smallest equivalent tree the rules find (see the module docstring)."""
    return explain(tree, assume_ranges).tree


def explain(tree: Node, assume_ranges: bool = False,
            positions: list[tuple[int, int]] | None = None) -> Explanation:
    """Simplify, recording every rewrite with the original node it touched.

    `positions` (from `node_positions(text)`) maps original pre-order node
    indices to (line, column); without it rewrites carry only the index.
    """
    tree = _tagged(tree)
    current, origin = tree, origin_of(tree)
    log: list[Rewrite] = []
    order = rules(assume_ranges)
    while True:
        start = current
        for rule in order:
            current, origin = rule.apply(current, origin, log)
        if current is start:
            break
    current, origin = fit(current, origin, tree, log)
    if positions is not None:
        log = [Rewrite(r.rule, r.node, r.reason, *positions[r.node]) for r in log]
    return Explanation(current, log, Size.of(tree), Size.of(current),
                       ASSUMPTIONS if assume_ranges else ())


def explain_text(text: str, source: str = "<string>", assume_ranges: bool = False) -> Explanation:
    """Parse a tree text (raising TreeError as the parser does) and explain its simplification."""
    from ..parse import parse_tree

    tree = parse_tree(text, source)
    return explain(tree, assume_ranges, node_positions(text))


def _tagged(tree: Node) -> Node:
    """Give untagged probms the draw key the interpreter would use for them:
    their pre-order position among the tree's probms.  Tagged ones keep theirs."""
    if all(n.tag is not None for n in walk(tree) if isinstance(n, Prob)):
        return tree
    counter = iter(range(1 << 40))

    def visit(n: Node) -> Node:
        if isinstance(n, Prob):
            k = next(counter)
            kids = tuple(visit(c) for c in n.children)
            return Prob(n.probs, kids, tag=n.tag if n.tag is not None else k)
        return with_children(n, tuple(visit(c) for c in n.children)) if n.children else n

    return visit(tree)
