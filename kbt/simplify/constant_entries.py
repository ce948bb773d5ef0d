"""An entry that never changes is a constant: compare with the constant.

`scratchpad` and `send_signal` start at 0 and only `set` changes them, so
with no `set` on them (or only sets of 0) they always hold 0.  A comparison
reading one becomes a comparison with the constant 0 -- the paper's
`ifge(0, detected_food)` -- and one reading two of them is decided outright.
"""

from __future__ import annotations

from ..format import format_number
from ..nodes import Compare, Const, Entry, Fixed, Node, Status, entry_name
from .analysis import Analysis, describe
from .engine import Change, Rule


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, Compare):
        return None
    fixed: list[int] = []

    def fold(o):
        if isinstance(o, Entry):
            v = an.constant_value(o.index)
            if v is not None:
                if o.index not in fixed:
                    fixed.append(o.index)
                return Const(v)
        return o

    left, right = fold(node.left), fold(node.right)
    if not fixed:
        return None
    why = " and ".join(_why(an, e) for e in fixed)
    if isinstance(left, Const) and isinstance(right, Const):
        ok = left.value < right.value if node.op == "lt" else left.value >= right.value
        res = Status.SUCCESS if ok else Status.FAILURE
        return Change(Fixed(res), f"{why}, so {describe(node)} always "
                                  f"{'succeeds' if ok else 'fails'}: {describe(Fixed(res))}")
    new = Compare(node.op, left, right)
    return Change(new, f"{why}, so {describe(node)} is {describe(new)}")


def _why(an: Analysis, entry: int) -> str:
    v = format_number(an.constant_value(entry))
    if entry in an.written:
        return f"{entry_name(entry)} is only ever set to {v}, its initial value"
    return f"{entry_name(entry)} is never written (always {v})"


constant_entries = Rule(
    "constant_entries", _rewrite,
    "comparisons on an entry that never changes compare with its constant value")
