"""Decorators whose child's status is already what they would return.

successd(c) turns c's SUCCESS and FAILURE into SUCCESS and passes RUNNING
through, so it is c itself when c never fails; failured(c) likewise when c
never succeeds.  A decorator over a decorator ignores the inner one's
result.  A decorator over a child that never returns RUNNING and does
nothing is its fixed result.
"""

from __future__ import annotations

from ..nodes import Decorator, Fixed, Node, Status, node_name
from .analysis import Analysis, F, S, describe
from .engine import Change, Rule


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, Decorator):
        return None
    c = node.child
    name = node_name(node)
    if isinstance(c, Decorator):
        return Change(Decorator(node.result, c.child),
                      f"{name} ignores the result of the {node_name(c)} inside it, which is dropped", at=(0,))
    info = an.info(c)
    if info.pure:
        leaf = Fixed(node.result)
        return Change(leaf, f"{name} ignores the status of {describe(c)}, which never returns RUNNING "
                            f"and does nothing, so it is {node_name(leaf)}()")
    other = F if node.result == Status.SUCCESS else S
    if not info.can & other:
        verb = "fails" if other == F else "succeeds"
        return Change(c, f"{describe(c)} never {verb}, so {name} around it changes nothing")
    return None


decorators = Rule("decorators", _rewrite, "decorators that cannot change their child's status")
