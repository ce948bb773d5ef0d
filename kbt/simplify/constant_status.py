"""A subtree that never returns RUNNING, does nothing and always returns the same
status is that status: `successl()` or `failurel()`.

Such a subtree is stateless (it never returns RUNNING, so none of its nodes
keeps memory past a tick), writes nothing anyone observes and moves no
motor; only its status is visible, and that status is fixed.
"""

from __future__ import annotations

from ..nodes import Fixed, Node, Status
from .analysis import Analysis, F, S, describe, status_text
from .engine import Change, Rule


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if isinstance(node, Fixed):
        return None
    info = an.info(node)
    if not info.pure or info.can not in (S, F):
        return None
    leaf = Fixed(Status.SUCCESS if info.can == S else Status.FAILURE)
    return Change(leaf, f"{describe(node)} never returns RUNNING, does nothing and always "
                        f"{status_text(info.can)}: {describe(leaf)}")


constant_status = Rule("constant_status", _rewrite,
                       "a subtree with no effect and one possible status becomes successl/failurel")
