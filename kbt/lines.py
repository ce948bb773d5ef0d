"""What a line is in a tree file: one definition for the parser, the header split and error display.

A line ends at LF, CRLF or a lone CR (Python's universal newlines) and
nowhere else: a form feed, vertical tab, NEL (U+0085), U+2028 or U+2029 is
a character inside a line (whitespace between tokens for the grammar if it
is a form feed, text if it is inside a comment, an error elsewhere), never
a line end. `str.splitlines` splits on all of those, so kbt never uses it on
tree text.
"""

from __future__ import annotations

import re

BOM = "\ufeff"
# The grammar's whitespace inside a line (grammars/kbt.lark: common.WS without the line ends).
BLANK = " \t\f"
_LINE_END = re.compile(r"\r\n?")


def normalize(text: str) -> str:
    """`text` with every line end as LF and without a leading byte-order mark."""
    if text.startswith(BOM):
        text = text[1:]
    return _LINE_END.sub("\n", text) if "\r" in text else text


def split_lines(text: str) -> list[str]:
    """The lines of `text` (line ends as in `normalize`), without their line ends.

    As `str.splitlines`: a final line end does not start another line.
    """
    text = normalize(text)
    lines = text.split("\n")
    if lines and lines[-1] == "" and text.endswith("\n"):
        lines.pop()
    return lines


def is_blank(line: str) -> bool:
    return not line.strip(BLANK)
