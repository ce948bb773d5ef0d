"""Box-drawn tables, printed without importing rich when rich would print plain text.

`kbt sim` prints one small table; rich (about a tenth of a second of a short run's start-up) renders
it the same way every time its output is not a terminal.  `render` gives exactly those lines -- the
same box characters, column widths, alignment, and title and caption word-wrapped and centred over
the table -- or None whenever the result could differ from rich's: output to a terminal (styles),
text that is not printable ASCII (character widths), or a table wider than the console (rich would
shrink and wrap its columns).  The caller then lets rich draw it.  tests/test_cli_table.py compares
the two on many tables and widths.
"""

from __future__ import annotations

import builtins
import itertools
import os
import sys
from collections.abc import Iterator, Sequence


def _printable(s: str) -> bool:
    """Printable ASCII only (' ' to '~'): one character, one cell.  (String tests, not a regular
    expression: compiling one costs a plain `kbt sim` 0.2 ms of start-up.)"""
    return s.isascii() and s.isprintable()


def _words(text: str) -> Iterator[tuple[int, str]]:
    """Each word of `text` with the blanks around it, and where it starts, as rich's word wrap splits lines:
    the matches of the regular expression \\s*\\S+\\s* (\\s: what str.isspace calls a blank), by hand."""
    i, n = 0, len(text)
    while True:
        j = i
        while j < n and text[j].isspace():
            j += 1
        if j == n:
            return
        while j < n and not text[j].isspace():
            j += 1
        while j < n and text[j].isspace():
            j += 1
        yield i, text[i:j]
        i = j


def plain_stdout() -> bool:
    """True when rich would write sys.stdout as plain text: not a terminal, UTF-8, no notebook."""
    if sys.platform == "win32" or hasattr(builtins, "get_ipython"):
        return False  # (legacy consoles and notebooks: rich's own rules)
    if not (getattr(sys.stdout, "encoding", None) or "utf-8").lower().startswith("utf"):
        return False  # rich draws ASCII boxes there
    compatible = os.environ.get("TTY_COMPATIBLE", "")
    if compatible in ("0", "1"):
        return compatible == "0"
    force = os.environ.get("FORCE_COLOR")
    if force is not None:
        return force == ""
    try:
        return not sys.stdout.isatty()
    except (AttributeError, ValueError):
        return True


def console_width() -> int | None:
    """The width rich gives a console on stdout (COLUMNS, else the first terminal of stdin/stdout/stderr, else 80)."""
    columns = os.environ.get("COLUMNS")
    if columns is not None and columns.isdigit():
        try:
            return int(columns)
        except ValueError:  # a digit int() does not read ('²'): rich fails there, let it say so
            return None
    width = None
    for fd in (0, 1, 2):
        try:
            width = os.get_terminal_size(fd).columns
        except (AttributeError, ValueError, OSError):
            continue
        break
    return width or 80


def _wrap(text: str, width: int) -> list[str]:
    """`text` word-wrapped to `width` columns as rich wraps it, blanks kept (a word longer than a line is cut)."""
    breaks: list[int] = []
    used = 0  # columns taken on the current line
    for start, word in _words(text):
        length = len(word.rstrip())
        if length <= width - used:
            used += len(word)
        elif length > width:  # no line can hold it: fold it into pieces of `width`
            pieces = [word[i:i + width] for i in range(0, len(word), width)]
            for piece in pieces:
                if start:
                    breaks.append(start)
                start += len(piece)
            used = len(pieces[-1])
        elif used:  # (then this is not the first word)
            breaks.append(start)
            used = len(word)
    bounds = [0, *breaks, len(text)]
    return [text[a:b] for a, b in itertools.pairwise(bounds)]


def _centred(text: str, width: int) -> list[str]:
    out = []
    for line in _wrap(text, width):
        line = line.rstrip()  # (no line is longer than `width` without its trailing blanks)
        left = (width - len(line)) // 2
        out.append(" " * left + line + " " * (width - left - len(line)))
    return out


def render(title: str, caption: str, headers: Sequence[str], right: Sequence[bool],
           rows: Sequence[Sequence[str]], width: int | None) -> str | None:
    """The lines rich prints for Table(title, caption) with these columns (right-justified where `right`)
    and rows, on a plain console `width` columns wide; None where rich's output could differ."""
    cells = [list(headers), *(list(r) for r in rows)]
    if width is None or any(len(r) != len(headers) for r in cells):
        return None
    if not all(_printable(s) for s in (title, caption, *(c for r in cells for c in r))):
        return None
    if any("[" in c or ":" in c for r in cells for c in r):
        return None  # rich reads cells as markup and emoji codes
    widths = [max(len(r[i]) for r in cells) + 2 for i in range(len(headers))]  # one blank either side
    table_width = sum(widths) + len(widths) + 1
    if table_width > width:
        return None

    def line(left: str, fill: str, mid: str, end: str) -> str:
        return left + mid.join(fill * w for w in widths) + end

    def row(r: Sequence[str], bar: str) -> str:
        return bar + bar.join(" " + (c.rjust(w - 2) if rt else c.ljust(w - 2)) + " "
                              for c, w, rt in zip(r, widths, right)) + bar

    out = _centred(title, table_width) if title else []
    out += [line("┏", "━", "┳", "┓"), row(headers, "┃"), line("┡", "━", "╇", "┩")]
    out += [row(r, "│") for r in rows]
    out.append(line("└", "─", "┴", "┘"))
    if caption:
        out += _centred(caption, table_width)
    return "".join(s + "\n" for s in out)
