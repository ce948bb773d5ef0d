"""kbt.parse's messages word for word, with file:line:col, for every class of bad input.

Users see these lines; mutation testing (tests/mutation/parse_encode.md) found
that the located tests of test_language.py check only a few words of each.
Each row is one bad input and the exact first line of the error.
"""

from __future__ import annotations

import pytest

from kbt.errors import TreeError
from kbt.parse import parse_tree


def first_line(text: str) -> str:
    with pytest.raises(TreeError) as info:
        parse_tree(text, "x.bt")
    return str(info.value).splitlines()[0]


def all_lines(text: str) -> list[str]:
    with pytest.raises(TreeError) as info:
        parse_tree(text, "x.bt")
    return [ln for ln in str(info.value).splitlines() if ln.startswith("x.bt:")]


EMPTY = [
    ("", "x.bt:1:1: no tree here: expected a node such as mf()"),
    ("   \n\n", "x.bt:1:1: no tree here: expected a node such as mf()"),
    ("# only a comment\n", "x.bt:1:17: no tree here: expected a node such as mf()"),
]


@pytest.mark.parametrize("text, message", EMPTY)
def test_no_tree(text, message):
    assert first_line(text) == message
