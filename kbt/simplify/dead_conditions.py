"""A check whose answer cannot change what its parent does is removed.

In a sequence whose last child always fails and does nothing, the child
before it -- if it never returns RUNNING and does nothing -- is irrelevant: whether it
succeeds (and the last child fails) or fails, the sequence fails in that
same tick with no effect either way.  Selectors are the dual, with a last
child that always succeeds.  (`seqm(mf(), ifge(x, 0), failurel())` is
`seqm(mf(), failurel())`.)
"""

from __future__ import annotations

from ..nodes import Node, Sel, Seq, node_name
from .analysis import Analysis, F, S, describe
from .engine import Change, Rule, collapse_note, rebuild


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, (Seq, Sel)) or len(node.children) < 2:
        return None
    end = F if isinstance(node, Seq) else S
    last = an.info(node.children[-1])
    if not (last.pure and last.can == end):
        return None
    i = len(node.children) - 2
    c = node.children[i]
    if not an.info(c).pure:
        return None
    rest = node.children[:i] + node.children[i + 1:]
    word = "fails" if end == F else "succeeds"
    return Change(rebuild(node, rest),
                  f"{describe(c)} does nothing and never returns RUNNING, and {node_name(node)} {word} "
                  f"whatever it returns (the next child always {word}): dropped" + collapse_note(node, rest),
                  at=(i,))


dead_conditions = Rule("dead_conditions", _rewrite,
                       "a no-op whose status cannot change its sequence's or selector's result")
