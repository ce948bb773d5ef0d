"""Comments in tree files.

The language has no strings, so every '#' starts a comment.  The formatter
keeps the header (the comment lines above the tree) and cannot place comments
inside a tree, so it reports them instead of dropping them silently.
"""

from __future__ import annotations

from .lines import BLANK, is_blank, split_lines


def split_header(text: str) -> tuple[str, list[int]]:
    """(header, lines of comments inside the tree).

    The header is the run of comment lines before the tree, right-stripped,
    without blank lines around it; inner comment lines are 1-based.
    """
    lines = split_lines(text)  # the grammar's lines (kbt.lines), so a comment is exactly what it ignores
    header: list[str] = []
    i = 0
    while i < len(lines) and (is_blank(lines[i]) or lines[i].lstrip(BLANK).startswith("#")):
        if not is_blank(lines[i]):
            header.append(lines[i].strip(BLANK))
        i += 1
    inner = [n + 1 for n in range(i, len(lines)) if "#" in lines[n]]
    return "\n".join(header), inner


def with_header(header: str, tree_text: str) -> str:
    return f"{header}\n{tree_text}" if header else tree_text
