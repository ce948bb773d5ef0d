"""Comparisons whose result is the same on every blackboard become a leaf.

`ifgevar(x, x)` always succeeds and `ifltvar(x, x)` always fails; a
comparison of a writable entry against a constant is decided when every
value the entry can hold (0 and the constants written to it) gives the same
answer.  Sensor entries are unbounded here; `--assume-ranges` adds
REFERENCE section 2's ranges (rule `assumed_ranges`).
"""

from __future__ import annotations

from ..nodes import Compare, Entry, Fixed, Node, Status, entry_name
from .analysis import Analysis, assumption_text, describe
from .engine import Change, Rule


def _leaf(ok: bool) -> Fixed:
    return Fixed(Status.SUCCESS if ok else Status.FAILURE)


def _verb(ok: bool) -> str:
    return "succeeds" if ok else "fails"


def _exact(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, Compare):
        return None
    ok = an.decide(node)
    if ok is None:
        return None
    a, b = node.left, node.right
    if isinstance(a, Entry) and a == b:
        why = f"{describe(node)} compares {entry_name(a.index)} with itself, so it"
    else:
        held = [f"{entry_name(o.index)} only ever holds {an.value_text(o.index)}"
                for o in (a, b) if isinstance(o, Entry) and o.index in an.values]
        why = (" and ".join(held) or "its operands are fixed") + f", so {describe(node)}"
    return Change(_leaf(ok), f"{why} always {_verb(ok)}: {describe(_leaf(ok))}")


def _ranged(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, Compare) or an.decide(node) is not None:
        return None
    ok = an.decide(node, ranges=True)
    if ok is None:
        return None
    assumed = [assumption_text(o.index) for o in (node.left, node.right)
               if isinstance(o, Entry) and an.bounds(o, True) != an.bounds(o, False)]
    return Change(_leaf(ok), f"assuming {' and '.join(assumed)} (--assume-ranges), "
                             f"{describe(node)} always {_verb(ok)}: {describe(_leaf(ok))}")


static_compares = Rule("static_compares", _exact,
                       "comparisons decided on every blackboard become successl/failurel")
assumed_ranges = Rule("assumed_ranges", _ranged,
                      "comparisons decided by the sensor ranges of REFERENCE section 2",
                      assume_ranges=True)
