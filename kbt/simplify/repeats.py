"""repeat(1, c) is c; a repeat of a child that never succeeds is the child;
repeat(n, repeat(m, c)) is repeat(n*m, c).

The counter only ever moves on a child's SUCCESS: with one success needed
the repeat passes every status through, and with no success possible it
passes FAILURE and RUNNING through unchanged.  Nested repeats succeed on
the (n*m)-th consecutive success of c, return RUNNING in between and reset
on its failure -- exactly one repeat with the product count.
"""

from __future__ import annotations

from ..nodes import MAX_REPEAT, Node, Repeat
from .analysis import Analysis, S, describe
from .engine import Change, Rule


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, Repeat):
        return None
    c = node.child
    if node.count == 1:
        return Change(c, f"repeat(1, ...) ticks {describe(c)} once per tick and passes its status "
                         "through, so it is that child")
    if not an.info(c).can & S:
        return Change(c, f"{describe(c)} never succeeds, so repeat({node.count}, ...) never counts "
                         "and passes its status through")
    if isinstance(c, Repeat) and node.count * c.count <= MAX_REPEAT:
        n = node.count * c.count
        return Change(Repeat(n, c.child), f"repeat({node.count}, repeat({c.count}, ...)) needs {n} "
                                          f"successes in a row: repeat({n}, ...)")
    return None


repeats = Rule("repeats", _rewrite, "repeats that count nothing, or nest")
