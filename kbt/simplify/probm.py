"""probm children no draw can choose are removed; a probm left with one
reachable child, or whose reachable children are all the same draw-free
subtree, is that child.

Reachability follows `kbt.interp.choose` exactly, in single precision (see
`analysis.reachable_children`): a child whose probability adds nothing to
the running sum is never chosen, nor is any child after the sum exceeds 1.
A sum of exactly 1 leaves the next child reachable: draws r >= 1 - 2**-25
round to 1.0 in single precision.

The removed children's probabilities go too; the running sums of the kept
ones are unchanged, so every draw picks the same child as before.  Draws
are per probm node (`Prob.tag`): a removed probm stops drawing and no other
node's draws shift.
"""

from __future__ import annotations

from ..format import format_number
from ..nodes import Node, Prob, node_name, walk
from .analysis import Analysis, cumulative, describe, reachable_children
from .engine import Change, Rule


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, Prob):
        return None
    ok = reachable_children(node.probs)
    name = node_name(node)
    acc = cumulative(node.probs)
    n = len(node.children)
    for i in range(n - 1):
        before = acc[i - 1] if i else 0.0
        if not ok[i] and before <= 1.0:
            # Its term adds nothing to the running sum: drop it and its probability.
            kids = node.children[:i] + node.children[i + 1:]
            probs = node.probs[:i] + node.probs[i + 1:]
            p = format_number(node.probs[i])
            why = "" if node.probs[i] == 0 else ", too small to change the running sum"
            return _done(node, kids, probs,
                         f"{describe(node.children[i])} in {name} has probability {p}{why}: never chosen",
                         at=(i,))
    cut = next((i for i in range(1, n) if acc[i - 1] > 1.0), None)
    if cut is not None:
        kids, probs = node.children[:cut], node.probs[: cut - 1]
        k = n - cut
        last = "its last child" if k == 1 else f"its last {k} children"
        return _done(node, kids, probs, f"the probabilities of {name} sum to {format_number(acc[cut - 1])} "
                     f"> 1 before child {cut + 1}, so {last} can never be chosen", at=(cut,))
    first = node.children[0]
    if all(c == first for c in node.children) and not any(isinstance(x, Prob) for x in walk(first)):
        return Change(first, f"every child of {name} is {describe(first)}, so the draw does not matter")
    return None


def _done(node: Prob, kids, probs, reason: str, at) -> Change:
    if len(kids) == 1:
        return Change(kids[0], reason + f"; {node_name(node)} is left with one child, which replaces it "
                      "(its draws are no longer used)", at=at)
    return Change(Prob(tuple(probs), tuple(kids), tag=node.tag), reason, at=at)


probm = Rule("probm", _rewrite, "probm children that no draw can choose")
