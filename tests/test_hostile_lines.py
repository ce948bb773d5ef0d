"""Line ends, byte-order marks and long numbers in tree text (issue 13: L2, U2, U5, C1, U6).

The class: the grammar, the header split and the error display agree on
what a line is (kbt.lines: LF, CRLF, lone CR; nothing else), so a header
comment survives `fmt --write` whole and the line under an error is the
line the position names.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kbt.comments import split_header, with_header
from kbt.errors import TreeError
from kbt.format import format_number, format_tree
from kbt.lines import normalize, split_lines
from kbt.parse import parse_tree

# Characters str.splitlines treats as line ends, and kbt does not (but \r, \r\n are line ends).
ODD = ["\f", "\v", "\x1c", "\x1d", "\x1e", "\x85", "\u2028", "\u2029"]
ENDS = ["\n", "\r\n", "\r"]

_words = st.sampled_from(["mf()", "ml()", "seqm2(", "selm2(", ")", ",", "ifgecon(density, 0.5)",
                          "bogus()", "repeat(3,", "1e-45", " ", "\t"])
_comment = st.builds(lambda parts: "#" + "".join(parts),
                     st.lists(st.sampled_from([" a", "b", *ODD, "#", "Δ"]), max_size=6))
_piece = st.one_of(_words, _comment, st.sampled_from(ENDS + ODD))


@settings(max_examples=600, deadline=None)
@given(st.lists(_piece, max_size=25))
def test_the_line_under_an_error_is_the_line_its_position_names(pieces):
    text = "".join(pieces)
    try:
        parse_tree(text, "t.bt")
    except TreeError as err:
        lines = split_lines(text)
        rendered = str(err).split("\n")
        for p in err.problems:
            assert 1 <= p.line <= max(len(lines), 1)
            head = f"t.bt:{p.line}:{p.col}: {p.message}"
            i = rendered.index(head)
            if p.line <= len(lines):
                want = "".join(c if c.isprintable() else "?" for c in lines[p.line - 1].expandtabs(1))
                if len(want) <= 200:
                    assert rendered[i + 1] == f"    {want}"
                    assert rendered[i + 2] == "    " + " " * (p.col - 1) + "^"
                    assert 1 <= p.col <= len(want) + 1


def _header_comments(text: str) -> list[str]:
    """The comment texts above the tree, as the grammar sees them (a comment runs to the line end)."""
    text = normalize(text)
    out = []
    for line in text.split("\n"):
        stripped = line.strip(" \t\f")
        if not stripped:
            continue
        if not stripped.startswith("#"):
            break
        out.append(stripped)
    return out


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(_comment, st.sampled_from(ENDS)), max_size=5), st.sampled_from(ENDS),
       st.sampled_from(["mf()", "seqm2(ml(),\n mr())", "selm2(mf(), ml())  "]))
def test_fmt_keeps_every_header_character_whatever_the_line_ends(comments, end, tree):
    text = "".join(c + e for c, e in comments) + tree + end
    node = parse_tree(text)
    header, inner = split_header(text)
    assert not inner
    # Nothing of a comment is lost (but trailing blanks), and the output is a fixed point (fmt --check).
    assert (header.split("\n") if header else []) == [c.rstrip(" \t\f") for c in _header_comments(text)]
    out = with_header(header, format_tree(node))
    assert parse_tree(out) == node
    assert with_header(split_header(out)[0], format_tree(parse_tree(out))) == out


@pytest.mark.parametrize("odd", ODD)
def test_an_odd_line_separator_inside_a_header_comment_is_comment_text(odd):
    text = f"# h{odd}more text\nmf()\n"
    header, _ = split_header(text)
    assert header == f"# h{odd}more text"
    assert with_header(header, format_tree(parse_tree(text))) == text  # fmt --check passes, nothing dropped


def test_a_lone_cr_ends_a_line_for_the_grammar_too():
    assert parse_tree("# comment\rmf()\r") == parse_tree("mf()")
    with pytest.raises(TreeError) as err:
        parse_tree("seqm2(\r  mf(),\r  bogus())\r", "t.bt")
    lines = str(err.value).split("\n")
    assert lines[0].startswith("t.bt:3:3: unknown node 'bogus'") and lines[1] == "      bogus())"


@pytest.mark.parametrize("sep", ["\f", "\x85", "\u2028"])
def test_error_excerpt_after_an_odd_separator_is_the_right_line(sep):
    text = f"seqm2(\n  mf(),\n  {sep if sep == chr(12) else ''}\n  bogus())\n"
    with pytest.raises(TreeError) as err:
        parse_tree(text, "t.bt")
    lines = str(err.value).split("\n")
    assert lines[0].startswith("t.bt:4:3: unknown node 'bogus'")
    assert lines[1] == "      bogus())"
    if sep != "\f":  # outside a comment NEL / U+2028 are not whitespace: an error at their place
        with pytest.raises(TreeError) as err:
            parse_tree(f"seqm2(mf(),{sep} ml())", "t.bt")
        assert str(err.value).startswith("t.bt:1:12: unexpected character")


def test_a_byte_order_mark_is_accepted():
    assert parse_tree("\ufeffmf()\n") == parse_tree("mf()")
    assert parse_tree("\ufeff# header\nmf()\n") == parse_tree("mf()")
    assert split_header("\ufeff# header\nmf()\n")[0] == "# header"


@pytest.mark.parametrize("template", ["repeat({n}, mf())", "ifgevar({n}, density)", "seqm{n}(mf(), ml())",
                                      "set({n}, 1)", "probm2({n}, mf(), ml())", "ifltcon(density, {n})"])
@pytest.mark.parametrize("digits", [4300, 4301, 5000, 20000])
def test_numbers_of_any_length_are_errors_at_their_place(template, digits):
    for n in ("9" * digits, "0" * digits + "5", "-" + "1" * digits):
        if n.startswith("-") and "seqm" in template:
            continue
        text = template.format(n=n)
        try:
            parse_tree(text, "t.bt")
        except TreeError as err:
            msg = str(err)
            assert msg.startswith("t.bt:1:") and len(msg.split("\n")[0]) < 300
        else:
            assert n.startswith("0")  # 0000...5 is 5


_f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=2000, deadline=None)
@given(_f32)
def test_numbers_print_as_the_shortest_text_that_reads_back(x):
    text = format_number(x)
    assert np.float32(float(text)) == np.float32(x)
    assert not re.search(r"\.0*e|e\+|\.e", text), text  # 1e-45, not 1.0e-45 or 1.e-45; 1e7, not 1e+7
    # The digits are the fewest that read back (numpy's unique repr of the float32).
    digits = text.split("e")[0].lstrip("-").replace(".", "").strip("0") or "0"
    unique = np.format_float_scientific(np.float32(x), unique=True).split("e")[0].lstrip("-")
    assert digits == (unique.replace(".", "").strip("0") or "0")


def test_readme_examples_of_numbers():
    assert format_number(1e-45) == "1e-45"
    assert format_number(-0.05853) == "-0.05853"
    assert format_number(1e7) == "1e7"
