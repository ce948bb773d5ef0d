"""A sequence directly inside a sequence is spliced into it (selectors alike).

With memory this is exact: the outer node remembers the inner one while it
runs and the inner one remembers its own child; the flat node remembers the
same child by its position in the longer list.  An inner failure resets
both and fails the outer node, as the flat node does; an inner success moves
the outer node on to the next child, as the flat node does.  The paper's
`seqm8` is this rule.
"""

from __future__ import annotations

from ..nodes import MAX_ARITY, Node, Sel, Seq, node_name
from .analysis import Analysis
from .engine import Change, Rule


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, (Seq, Sel)):
        return None
    kids = node.children
    for i, c in enumerate(kids):
        if type(c) is type(node) and len(kids) - 1 + len(c.children) <= MAX_ARITY:
            new = type(node)(kids[:i] + c.children + kids[i + 1:])
            return Change(new, f"{node_name(c)} directly inside {node_name(node)} is spliced into it: "
                               f"{node_name(new)}", at=(i,))
    return None


flatten = Rule("flatten", _rewrite, "a sequence in a sequence (a selector in a selector) becomes one node")
