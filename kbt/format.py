"""Tree -> text: the canonical form.

Two styles of the same canonical text: the paper's indented layout (the
default; one node per line, children indented four spaces) and a compact
one-line form.  Names are the suffixed canonical ones (`seqm3`), entries are
written by their ASCII names, constants in the shortest decimal that reads
back as the same single-precision value.
"""

from __future__ import annotations

import numpy as np

from .nodes import (
    Compare,
    Const,
    Entry,
    Node,
    Prob,
    Repeat,
    Set,
    entry_name,
    node_name,
)

INDENT = "    "


def format_number(x: float) -> str:
    """Shortest text that reads back as the same single-precision value."""
    v = np.float32(x)
    if v != 0 and not (1e-4 <= abs(v) < 1e7):
        # trim="-": no trailing zeros and no lone point (1e-45, not 1.0e-45); no '+' in the exponent.
        return np.format_float_scientific(v, unique=True, trim="-", exp_digits=1).replace("e+", "e")
    return np.format_float_positional(v, unique=True, trim="0")


def _operand(o: Entry | Const) -> str:
    return entry_name(o.index) if isinstance(o, Entry) else format_number(o.value)


def _scalars(node: Node) -> list[str]:
    match node:
        case Prob(probs=probs):
            return [format_number(p) for p in probs]
        case Repeat(count=c):
            return [str(c)]
        case Compare(left=a, right=b):
            return [_operand(a), _operand(b)]
        case Set(entry=w, value=k):
            return [entry_name(w), format_number(k)]
    return []


def format_tree(node: Node, compact: bool = False) -> str:
    """The canonical text of `node`, ending with a newline."""
    lines: list[str] = []
    if compact:
        return _compact(node) + "\n"
    _indented(node, 0, lines, "")
    return "\n".join(lines) + "\n"


def _compact(node: Node) -> str:
    parts = _scalars(node) + [_compact(c) for c in node.children]
    return f"{node_name(node)}({', '.join(parts)})"


def _indented(node: Node, level: int, lines: list[str], tail: str) -> None:
    pad = INDENT * level
    if not node.children:
        lines.append(f"{pad}{_compact(node)}{tail}")
        return
    scalars = _scalars(node)
    lines.append(f"{pad}{node_name(node)}(" + (", ".join(scalars) + "," if scalars else ""))
    kids = node.children
    for i, child in enumerate(kids):
        last = i == len(kids) - 1
        _indented(child, level + 1, lines, (")" if last else ",") + (tail if last else ""))
