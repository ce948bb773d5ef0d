"""Sequences and selectors: drop no-op children, cut unreachable ones.

A sequence moves past a child only when it succeeds.  A child that never
returns RUNNING, does nothing and always succeeds can be dropped: the
sequence's memory only ever points at children that can run, and the
children after it shift down by one, with the same behaviour.  A child that
can never succeed (FAILURE or RUNNING only; a move, for one, is SUCCESS or
RUNNING) is the last one ever ticked: the rest are cut.  Selectors are the
dual.  Moves are never dropped -- they write `motors` -- and a move's
RUNNING (a second move in the same tick) is a status like any other.
"""

from __future__ import annotations

from ..nodes import Node, Sel, Seq, node_name
from .analysis import Analysis, F, S, describe
from .engine import Change, Rule, collapse_note, rebuild


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, (Seq, Sel)):
        return None
    kids = node.children
    name = node_name(node)
    go = S if isinstance(node, Seq) else F
    word = "succeeds" if go == S else "fails"
    for i, c in enumerate(kids):
        info = an.info(c)
        if info.pure and info.can == go:
            rest = kids[:i] + kids[i + 1:]
            return Change(rebuild(node, rest), f"{describe(c)} always {word} at once and does nothing: "
                          f"dropped from {name}" + collapse_note(node, rest), at=(i,))
        if not info.can & go and i + 1 < len(kids):
            rest = kids[: i + 1]
            k = len(kids) - i - 1
            after = "the child after it in" if k == 1 else f"the {k} children after it in"
            return Change(rebuild(node, rest),
                          f"{describe(c)} never {word}, so {after} {name} {'is' if k == 1 else 'are'} "
                          "never ticked" + collapse_note(node, rest), at=(i,))
    return None


prune = Rule("prune", _rewrite, "sequence/selector children that are no-ops or never ticked")
