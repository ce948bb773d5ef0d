"""A `set` nobody can observe is `successl()`.

`set(scratchpad, k)` matters only if some comparison reads scratchpad;
`send_signal` is read by the robot's messages, so a set of it always
matters -- unless every write stores the entry's initial 0, when no write
ever changes it.
"""

from __future__ import annotations

from ..format import format_number
from ..nodes import SEND_SIGNAL, Fixed, Node, Set, Status, entry_name
from .analysis import Analysis, describe
from .engine import Change, Rule


def _rewrite(node: Node, an: Analysis) -> Change | None:
    if not isinstance(node, Set) or an.set_observable(node):
        return None
    name = entry_name(node.entry)
    if node.entry != SEND_SIGNAL and node.entry not in an.read:
        why = f"{name} is never read, so {describe(node)} has no effect"
    else:
        why = (f"{name} only ever holds {format_number(node.value)}, so {describe(node)} "
               "changes nothing")
    return Change(Fixed(Status.SUCCESS), f"{why}: successl()")


dead_sets = Rule("dead_sets", _rewrite, "a set whose value nobody observes becomes successl()")
