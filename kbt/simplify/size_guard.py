"""Keep the promise that simplifying never makes a tree larger in bytes.

Every rule shrinks the tree or leaves its size alone, except
`constant_entries`: `ifgevar(x, send_signal)` is 4 bytes and
`ifgecon(x, 0.0)` is 7 (a float instead of an entry index).  It is worth it
for reading, and usually paid for by what the constant lets other rules
remove; when it is not, this step writes just enough of those constants --
first in pre-order -- back as the always-zero entry they came from, 3 bytes
each.  That always suffices: `bytes - 3 * (constant-0 operands)` never
grows under any rule, so turning every such operand back gives at most
the original size.  A writable entry with no `set` left in the tree is
always 0, so comparing with it is comparing with 0.
"""

from __future__ import annotations

import math

from ..nodes import WRITABLE, Compare, Const, Entry, Node, Set, entry_name, tree_bytes, walk, with_children
from .analysis import describe
from .engine import Origin, Rewrite

ENTRY_SAVES = 3  # bytes: a 4-byte float operand becomes a 1-byte entry index


def _is_zero(o) -> bool:
    return isinstance(o, Const) and o.value == 0.0 and math.copysign(1.0, o.value) > 0


def fit(tree: Node, origin: Origin, original: Node, log: list[Rewrite]) -> tuple[Node, Origin]:
    budget = tree_bytes(original)
    excess = tree_bytes(tree) - budget
    if excess <= 0:
        return tree, origin
    zero = [w for w in WRITABLE if not any(isinstance(n, Set) and n.entry == w for n in walk(tree))]
    if not zero:
        return tree, origin
    first_nodes = list(walk(original))
    todo = -(-excess // ENTRY_SAVES)

    def visit(n: Node, o: Origin) -> Node:
        nonlocal todo
        if n.children:
            kids = tuple(visit(c, oc) for c, oc in zip(n.children, o.kids))
            return n if all(a is b for a, b in zip(kids, n.children)) else with_children(n, kids)
        if todo <= 0 or not isinstance(n, Compare):
            return n
        sides = [n.left, n.right]
        was = first_nodes[o.index]
        changed, saved = False, []
        for k in (0, 1):
            if todo > 0 and _is_zero(sides[k]):
                changed = True
                w = zero[0]
                if isinstance(was, Compare):
                    old = (was.left, was.right)[k]
                    if isinstance(old, Entry) and old.index in zero:
                        w = old.index
                sides[k] = Entry(w)
                todo -= 1
                saved.append(w)
        if not changed:
            return n
        new = Compare(n.op, sides[0], sides[1])
        names = " and ".join(sorted({entry_name(w) for w in saved}))
        log.append(Rewrite("size_guard", o.index,
                           f"{describe(n)} is written {describe(new)} ({names} is always 0): the constant "
                           f"costs {ENTRY_SAVES} bytes more, and the result must not be larger than the "
                           f"original ({budget} bytes)"))
        return new

    return visit(tree, origin), origin
