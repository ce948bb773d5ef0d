"""Source positions of a tree text's nodes, in pre-order.

The parser builds one node per `call` of the grammar and keeps the calls'
order, so the i-th call in pre-order is the i-th node of `walk(tree)`.
"""

from __future__ import annotations

import lark

from ..parse import parse_raw


def node_positions(text: str) -> list[tuple[int, int]]:
    """(line, column) of every node of the tree in `text`, pre-order; `text` must parse."""
    call = parse_raw(text).children[0]
    out: list[tuple[int, int]] = []
    stack = [call]
    while stack:
        t = stack.pop()
        out.append((t.meta.line, t.meta.column))
        stack.extend(reversed([c for c in t.children[1:] if isinstance(c, lark.Tree) and c.data == "call"]))
    return out
