"""Tree -> text: the canonical form.

Two styles of the same canonical text: the paper's indented layout (the
default; one node per line, children indented four spaces) and a compact
one-line form.  Names are the suffixed canonical ones (`seqm3`), entries are
written by their ASCII names, constants in the shortest decimal that reads
back as the same single-precision value.
"""

from __future__ import annotations

import math

from .nodes import (
    Compare,
    Const,
    Entry,
    Node,
    Prob,
    Repeat,
    Set,
    entry_name,
    f32,
    node_name,
)

INDENT = "    "


# The float32 nearest 1e-4: numpy's printing (what this reproduces) compares in float32.
_SMALL = f32(1e-4)


def _shortest_digits(v: float) -> tuple[str, int]:
    """The fewest significant digits that read back as the float32 `v` > 0: (digits, e), v ~ d.ddd x 10^e.

    Of the p-digit decimals nearest v, the nearest that reads back wins (next to a power of two the
    interval that reads back as v is wider above v than below it, so a neighbour may be the only one).
    """
    for p in range(1, 10):
        mantissa, e = f"{v:.{p - 1}e}".split("e")
        digits, exp = int(mantissa.replace(".", "")), int(e)
        for c in (digits, digits + 1, digits - 1):
            if f32(float(f"{c}e{exp - p + 1}")) == v:
                s = str(c)
                return s.rstrip("0") or "0", exp + len(s) - p
    raise AssertionError(f"no decimal of 9 digits reads back as {v!r}")  # every float32 has one


def format_number(x: float) -> str:
    """Shortest text that reads back as the same single-precision value.

    The same text as numpy's `format_float_positional(unique=True, trim="0")` for
    1e-4 <= |v| < 1e7 and `format_float_scientific(unique=True, trim="-", exp_digits=1)`
    (without '+') otherwise; the test suite compares the two on random float32s.
    """
    v = f32(x)
    if math.isnan(v):
        return "nan"
    sign = "-" if math.copysign(1.0, v) < 0 else ""
    a = abs(v)
    if math.isinf(a):
        return sign + "inf"
    if a == 0:
        return sign + "0.0"
    d, e = _shortest_digits(a)
    if not (_SMALL <= a < 1e7):
        return f"{sign}{d[0]}{'.' + d[1:] if len(d) > 1 else ''}e{e}"
    if e >= 0:
        return f"{sign}{d[:e + 1].ljust(e + 1, '0')}.{d[e + 1:] or '0'}"
    return f"{sign}0.{'0' * (-e - 1)}{d}"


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
