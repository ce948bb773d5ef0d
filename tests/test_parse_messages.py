"""kbt.parse's messages word for word, with file:line:col, for every class of bad input.

Users see these lines; mutation testing (tests/mutation/parse_encode.md) found
that the located tests of test_language.py check only a few words of each.
Each row is one bad input and the exact error lines (`source:line:col:
message`), in the order the error shows them.  Positions were checked by
hand: lines and columns count from 1, a tab or form feed is one column.
"""

from __future__ import annotations

import random
import re

import pytest

from kbt.errors import TreeError
from kbt.format import format_tree
from kbt.nodes import (
    MAX_ARITY,
    Compare,
    Const,
    Decorator,
    Entry,
    Move,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    count_nodes,
    with_children,
)
from kbt.parse import MAX_DEPTH, parse_raw, parse_tree, validate
from kbt.randtree import random_tree


def error_lines(text: str) -> list[str]:
    with pytest.raises(TreeError) as info:
        parse_tree(text, "x.bt")
    return [ln for ln in str(info.value).splitlines() if ln.startswith("x.bt:")]


def plain_id(text: str) -> str:
    """A plain test id (mutmut passes ids back to pytest: no escapes, no brackets)."""
    return re.sub(r"[^A-Za-z0-9(),.+-]+", "_", text)[:40]


def table(rows):
    return pytest.mark.parametrize("text, lines", rows, ids=[plain_id(r[0]) for r in rows])


NO_TREE = "no tree here: expected a node such as mf()"
EOF_ = "unexpected end of file: the tree is incomplete"

# Nothing but whitespace and comments: located at the end of the last
# non-blank line, or 1:1 when there is none.
EMPTY = [
    ("", [f"x.bt:1:1: {NO_TREE}"]),
    ("   \n\n", [f"x.bt:1:1: {NO_TREE}"]),
    ("  \t\n", [f"x.bt:1:1: {NO_TREE}"]),
    ("\f", [f"x.bt:1:1: {NO_TREE}"]),
    ("# only a comment\n", [f"x.bt:1:17: {NO_TREE}"]),
    ("\n\n# c\n", [f"x.bt:3:4: {NO_TREE}"]),
    ("#a\n#bb\n", [f"x.bt:2:4: {NO_TREE}"]),
    ("#a\r\n#bb  \r\n\r\n", [f"x.bt:2:4: {NO_TREE}"]),
]

# The text stops inside the tree: located just past its last non-blank
# character, with what the grammar would have taken there.
TRUNCATED = [
    ("mf", [f"x.bt:1:3: {EOF_} (expected '(')"]),
    ("density", [f"x.bt:1:8: {EOF_} (expected '(')"]),
    ("mf(", [f"x.bt:1:4: {EOF_} (expected ')', a name or a number)"]),
    ("seqm2(", [f"x.bt:1:7: {EOF_} (expected ')', a name or a number)"]),
    ("seqm2(mf(),", [f"x.bt:1:12: {EOF_} (expected ')', a name or a number)"]),
    ("seqm2(mf(),\n  \n", [f"x.bt:1:12: {EOF_} (expected ')', a name or a number)"]),
    ("mf(\t\f", [f"x.bt:1:4: {EOF_} (expected ')', a name or a number)"]),
    ("mf( # c\n", [f"x.bt:1:8: {EOF_} (expected ')', a name or a number)"]),
    ("mf( # XX\n", [f"x.bt:1:9: {EOF_} (expected ')', a name or a number)"]),
    ("mf( # c\x85\u2028\n", [f"x.bt:1:10: {EOF_} (expected ')', a name or a number)"]),  # text in a comment
    ("seqm2(mf(), ml()", [f"x.bt:1:17: {EOF_} (expected ')' or ',')"]),
    ("seqm2(\n  mf(),\n  ml()\n\n", [f"x.bt:3:7: {EOF_} (expected ')' or ',')"]),
    ("repeat(3", [f"x.bt:1:9: {EOF_} (expected ')' or ',')"]),
    ("repeat(3,", [f"x.bt:1:10: {EOF_} (expected ')', a name or a number)"]),
    ("ifltcon(density, 0.5", [f"x.bt:1:21: {EOF_} (expected ')' or ',')"]),
]

# A token the grammar cannot take there: the token, and what it could take
# (one item, two joined by "or", more as "a, b or c").
UNEXPECTED = [
    ("(", ["x.bt:1:1: unexpected '(', expected a name"]),
    (")", ["x.bt:1:1: unexpected ')', expected a name"]),
    (",", ["x.bt:1:1: unexpected ',', expected a name"]),
    ("1", ["x.bt:1:1: unexpected '1', expected a name"]),
    ("mf()(", ["x.bt:1:5: unexpected '(', expected end of file"]),
    ("mf())", ["x.bt:1:5: unexpected ')', expected end of file"]),
    ("mf() mf()", ["x.bt:1:6: unexpected 'mf', expected end of file"]),
    ("mf(,)", ["x.bt:1:4: unexpected ',', expected ')', a name or a number"]),
    ("seqm2(,)", ["x.bt:1:7: unexpected ',', expected ')', a name or a number"]),
    ("mf(()", ["x.bt:1:4: unexpected '(', expected ')', a name or a number"]),
    ("ifltcon(density 0.5)", ["x.bt:1:17: unexpected '0.5', expected '(', ')' or ','"]),
    ("seqm2(mf() ml())", ["x.bt:1:12: unexpected 'ml', expected ')' or ','"]),
    ("mf(1 2)", ["x.bt:1:6: unexpected '2', expected ')' or ','"]),
    ("repeat(3 mf())", ["x.bt:1:10: unexpected 'mf', expected ')' or ','"]),
    ("seqm2(\n  mf()\n  ml())", ["x.bt:3:3: unexpected 'ml', expected ')' or ','"]),
    # characters no token starts with
    ("seqm2(mf(), @)", ["x.bt:1:13: unexpected character '@'"]),
    ("mf()$", ["x.bt:1:5: unexpected character '$'"]),
    ("\x00", ["x.bt:1:1: unexpected character '\\x00'"]),
    ("mf(\v)", ["x.bt:1:4: unexpected character '\\x0b'"]),
    ("seqm2(mf(),\n  ml() ~)", ["x.bt:2:8: unexpected character '~'"]),
]


@table(EMPTY + TRUNCATED + UNEXPECTED)
def test_syntax_errors(text, lines):
    assert error_lines(text) == lines


NAMES = [
    ("sqm2(mf(), ml())", ["x.bt:1:1: unknown node 'sqm2' (did you mean 'seqm2'?)"]),
    ("zzzz()", ["x.bt:1:1: unknown node 'zzzz'"]),
    ("mf2()", ["x.bt:1:1: unknown node 'mf2' (did you mean 'mf'?)"]),
    ("repeat5(1, mf())", ["x.bt:1:1: unknown node 'repeat5' (did you mean 'repeat'?)"]),
    # an unknown node's children are still checked
    ("bogus(mf(1))", ["x.bt:1:1: unknown node 'bogus'", "x.bt:1:7: mf takes the form mf(), got 1 argument"]),
    ("bogus(\n  bogus2(), mf())", ["x.bt:1:1: unknown node 'bogus'", "x.bt:2:3: unknown node 'bogus2'"]),
    ("seqm2(mf(), bogus())", ["x.bt:1:13: unknown node 'bogus'"]),
    ("successd(bogus())", ["x.bt:1:10: unknown node 'bogus'"]),
    ("repeat(2, bogus())", ["x.bt:1:11: unknown node 'bogus'"]),
    ("probm2(0.5, mf(), bogus())", ["x.bt:1:19: unknown node 'bogus'"]),
    ("ifltvar(foo, density)", ["x.bt:1:9: unknown blackboard entry 'foo'"]),
    ("iflt(densty, 1)", ["x.bt:1:6: unknown blackboard entry 'densty' (did you mean 'density'?)"]),
    ("iflt(mf, 1)", ["x.bt:1:6: unknown blackboard entry 'mf' (a node needs parentheses: mf())"]),
    ("ifltvar(density, mf)", ["x.bt:1:18: unknown blackboard entry 'mf' (a node needs parentheses: mf())"]),
]

FORMS = [
    # arguments after children: located at the first one after the first child
    ("repeat(mf(), 2)", ["x.bt:1:14: repeat: arguments come before children: repeat(count, child)"]),
    ("repeat(mf(), 1, ml(), 2)", [
        "x.bt:1:1: repeat takes the form repeat(count, child), got 2 arguments and 2 children",
        "x.bt:1:14: repeat: arguments come before children: repeat(count, child)"]),
    ("probm2(mf(), 0.5, ml())", [
        "x.bt:1:14: probm2: arguments come before children: probmN(p0, ..., pN-2, child0, ..., childN-1)"]),
    ("set(mf(), 1, 2)", ["x.bt:1:1: set takes the form set(entry, constant), got 1 child",
                         "x.bt:1:11: set: arguments come before children: set(entry, constant)"]),
    # counts, singular and plural
    ("set(1, 2, 3)", ["x.bt:1:1: set takes the form set(entry, constant), got 3 arguments"]),
    ("successd(mf(), ml())", ["x.bt:1:1: successd takes the form successd(child), got 2 children"]),
    ("successd()", ["x.bt:1:1: successd takes the form successd(child), got 0 children"]),
    ("repeat(1, 2, mf(), ml())", [
        "x.bt:1:1: repeat takes the form repeat(count, child), got 2 arguments and 2 children"]),
    ("mf(1, mf())", ["x.bt:1:1: mf takes the form mf(), got 1 argument and 1 child"]),
    # with the wrong form, each argument is still checked against its kind
    ("ifltvar(foo)", ["x.bt:1:1: ifltvar takes the form ifltvar(entry, entry), got 1 argument",
                      "x.bt:1:9: unknown blackboard entry 'foo'"]),
    ("ifltcon(1.5, foo, mf())", [
        "x.bt:1:1: ifltcon takes the form ifltcon(entry, constant), got 1 child",
        "x.bt:1:9: expected a blackboard entry (a name or an index 0..9), got constant 1.5",
        "x.bt:1:14: expected a constant, got name 'foo'"]),
    ("repeat(x, y)", ["x.bt:1:1: repeat takes the form repeat(count, child), got 2 arguments and 0 children",
                      "x.bt:1:8: expected a repeat count, got name 'x'"]),
    ("seqm2(successd(1), repeat(0, mf()))", [
        "x.bt:1:7: successd takes the form successd(child), got 1 argument and 0 children",
        "x.bt:1:27: repeat count must be 1..255, got 0"]),
]

COMPOSITES = [
    ("seqm2(1, foo, mf(), ml())", ["x.bt:1:7: seqm2 takes only child nodes, not constant 1",
                                   "x.bt:1:10: seqm2 takes only child nodes, not name foo"]),
    ("selm2(mf, ml())", ["x.bt:1:7: selm2 takes only child nodes, not name mf (did you mean mf()?)"]),
    ("seqm(density, mf(), ml())", ["x.bt:1:6: seqm takes only child nodes, not name density"]),
    ("seqm2(mf(), 1, ml())", ["x.bt:1:13: seqm2 takes only child nodes, not constant 1"]),
    ("seqm3(mf(), ml())", ["x.bt:1:1: seqm3 takes 3 children, got 2"]),
    ("probm2(0.5, 0.5)", ["x.bt:1:1: probm2 takes 2 children, got 0"]),
    # names and suffixes are shown whole up to 40 characters, then cut with their length
    ("seqm" + "9" * 36 + "(mf(), ml())", [f"x.bt:1:1: seqm{'9' * 36} takes {'9' * 36} children, got 2"]),
    ("seqm" + "9" * 37 + "(mf(), ml())", [f"x.bt:1:1: seqm{'9' * 16}...(41 characters) takes {'9' * 37} children, got 2"]),
    ("selm" + "1" * 41 + "(mf(), ml())",
     [f"x.bt:1:1: selm{'1' * 16}...(45 characters) takes {'1' * 20}...(41 characters) children, got 2"]),
    ("seqm" + "1" * 31 + "(mf(), ml())", [f"x.bt:1:1: seqm{'1' * 31} takes {'1' * 31} children, got 2"]),
    ("seqm(mf())", ["x.bt:1:1: seqm takes 2 to 63 children, got 1"]),
    ("probm(mf())", ["x.bt:1:1: probm takes 2 to 63 children, got 1"]),
    ("seqm1(mf())", ["x.bt:1:1: seqm takes 2 to 63 children, got 1"]),
    ("selm64(" + ", ".join(["mf()"] * 64) + ")", ["x.bt:1:1: selm takes 2 to 63 children, got 64"]),
    ("probm3(0.5, mf(), ml(), mr())", ["x.bt:1:1: probm3 with 3 children takes 2 probabilities before them, got 1"]),
    ("probm2(mf(), ml())", ["x.bt:1:1: probm2 with 2 children takes 1 probability before them, got 0"]),
    ("probm2(-1, bogus(), mf())", ["x.bt:1:8: probability must not be negative, got -1.0",
                                   "x.bt:1:12: unknown node 'bogus'"]),
]

ARGUMENTS = [
    # probabilities
    ("probm2(density, mf(), ml())", ["x.bt:1:8: expected a probability, got blackboard entry 'density'"]),
    ("probm2(foo, mf(), ml())", ["x.bt:1:8: expected a probability, got name 'foo'"]),
    ("probm2(mf, mf(), ml())", ["x.bt:1:8: expected a probability, got name 'mf' (did you mean mf()?)"]),
    ("probm2(1e999, mf(), ml())", ["x.bt:1:8: probability must be a finite number, got inf"]),
    ("probm2(1e39, mf(), ml())", ["x.bt:1:8: probability must be a finite number, got inf"]),
    ("probm2(-1e-30, mf(), ml())", ["x.bt:1:8: probability must not be negative, got -1e-30"]),
    # entries given as numbers: whole, 0..9
    ("set(3.0, 1)", ["x.bt:1:5: expected a blackboard entry (a name or an index 0..9), got constant 3.0"]),
    ("ifltvar(10, density)", ["x.bt:1:9: expected a blackboard entry (a name or an index 0..9), got constant 10"]),
    ("ifltvar(+1, density)", ["x.bt:1:9: expected a blackboard entry (a name or an index 0..9), got constant +1"]),
    ("ifltvar(0, density)", ["x.bt:1:9: entry 0 cannot be read by a comparison: trees read entries 1..9"]),
    ("ifltvar(" + "1" * 40 + ", density)",
     [f"x.bt:1:9: expected a blackboard entry (a name or an index 0..9), got constant {'1' * 40}"]),
    ("ifltvar(" + "1" * 41 + ", density)",
     [f"x.bt:1:9: expected a blackboard entry (a name or an index 0..9), got constant {'1' * 20}...(41 characters)"]),
    ("set(10, 1)", ["x.bt:1:5: expected a blackboard entry (a name or an index 0..9), got constant 10"]),
    # what set may write
    ("set(0, 1)", ["x.bt:1:5: set cannot write motors: only scratchpad (1) and send_signal (2) are writable"]),
    ("set(motors, 1)", ["x.bt:1:5: set cannot write motors: only scratchpad (1) and send_signal (2) are writable"]),
    ("set(3, 1)", ["x.bt:1:5: set cannot write received_signal: only scratchpad (1) and send_signal (2) are writable"]),
    ("set(detected_food, 1)",
     ["x.bt:1:5: set cannot write detected_food: only scratchpad (1) and send_signal (2) are writable"]),
    # constants
    ("set(scratchpad, 1e39)", ["x.bt:1:17: constant is out of single-precision range"]),
    ("set(scratchpad, density)", ["x.bt:1:17: expected a constant, got blackboard entry 'density'"]),
    ("set(scratchpad, foo)", ["x.bt:1:17: expected a constant, got name 'foo'"]),
    ("set(scratchpad, mf)", ["x.bt:1:17: expected a constant, got name 'mf' (did you mean mf()?)"]),
    # generic comparisons' operands
    ("iflt(motors, 1)", ["x.bt:1:6: entry 0 cannot be read by a comparison: trees read entries 1..9"]),
    ("iflt(1e39, density)", ["x.bt:1:6: constant is out of single-precision range"]),
    ("iflt(density, 1e39)", ["x.bt:1:15: constant is out of single-precision range"]),
    ("iflt(foo, 1)", ["x.bt:1:6: unknown blackboard entry 'foo'"]),
    ("ifge(0.5, -1)", ["x.bt:1:1: ifge compares two constants: at least one operand must be a blackboard entry"]),
    ("iflt(1, 2)", ["x.bt:1:1: iflt compares two constants: at least one operand must be a blackboard entry"]),
    # repeat counts: whole numbers 1..255
    ("repeat(density, mf())", ["x.bt:1:8: expected a repeat count, got blackboard entry 'density'"]),
    ("repeat(mf, mf())", ["x.bt:1:8: expected a repeat count, got name 'mf' (did you mean mf()?)"]),
    ("repeat(foo, mf())", ["x.bt:1:8: expected a repeat count, got name 'foo'"]),
    ("repeat(2.5, mf())", ["x.bt:1:8: repeat count must be a whole number 1..255, got 2.5"]),
    ("repeat(1e2, mf())", ["x.bt:1:8: repeat count must be a whole number 1..255, got 1e2"]),
    ("repeat(0.5e1, mf())", ["x.bt:1:8: repeat count must be a whole number 1..255, got 0.5e1"]),
    ("repeat(-0, mf())", ["x.bt:1:8: repeat count must be 1..255, got -0"]),
    ("repeat(-1, mf())", ["x.bt:1:8: repeat count must be 1..255, got -1"]),
    ("repeat(-255, mf())", ["x.bt:1:8: repeat count must be 1..255, got -255"]),
    ("repeat(0, mf())", ["x.bt:1:8: repeat count must be 1..255, got 0"]),
    ("repeat(256, mf())", ["x.bt:1:8: repeat count must be 1..255, got 256"]),
    ("repeat(" + "9" * 31 + ", mf())", [f"x.bt:1:8: repeat count must be 1..255, got {'9' * 31}"]),
    ("repeat(" + "9" * 41 + ", mf())", [f"x.bt:1:8: repeat count must be 1..255, got {'9' * 20}...(41 characters)"]),
    ("repeat(-" + "9" * 39 + ", mf())", [f"x.bt:1:8: repeat count must be 1..255, got -{'9' * 39}"]),
    ("repeat(" + "9" * 5000 + ", mf())", [f"x.bt:1:8: repeat count must be 1..255, got {'9' * 20}...(5000 characters)"]),
    # every problem, in text order
    ("ifltvar(foo, bar)", ["x.bt:1:9: unknown blackboard entry 'foo'", "x.bt:1:14: unknown blackboard entry 'bar'"]),
    ("repeat(0, bogus())", ["x.bt:1:8: repeat count must be 1..255, got 0", "x.bt:1:11: unknown node 'bogus'"]),
    ("seqm2(\n    repeat(0,\n        mf()),\n    set(foo, 1))", [
        "x.bt:2:12: repeat count must be 1..255, got 0", "x.bt:4:9: unknown blackboard entry 'foo'"]),
]


@table(NAMES + FORMS + COMPOSITES + ARGUMENTS)
def test_checking_errors(text, lines):
    assert error_lines(text) == lines


# Accepted spellings at the edges of the rules above.
ACCEPTED = [
    ("seqm" + "0" * 40 + "2(mf(), ml())", Seq((Move(3), Move(1)))),  # a suffix is a number: leading zeros
    ("selm(mf(), ml(), mr())", Sel((Move(3), Move(1), Move(2)))),
    ("probm(0.5, mf(), ml())", Prob((0.5,), (Move(3), Move(1)), tag=0)),
    ("probm2(-0.0, mf(), ml())", Prob((-0.0,), (Move(3), Move(1)), tag=0)),
    ("probm2(0, mf(), ml())", Prob((0.0,), (Move(3), Move(1)), tag=0)),
    ("repeat(+3, mf())", Repeat(3, Move(3))),
    ("repeat(0003, mf())", Repeat(3, Move(3))),
    ("repeat(1, mf())", Repeat(1, Move(3))),
    ("repeat(255, mf())", Repeat(255, Move(3))),
    ("ifltcon(1, 2)", Compare("lt", Entry(1), Const(2.0))),  # an entry by index
    ("ifgevar(9, 1)", Compare("ge", Entry(9), Entry(1))),
    ("iflt(2, density)", Compare("lt", Const(2.0), Entry(6))),
    ("ifge(density, -2)", Compare("ge", Entry(6), Const(-2.0))),
    ("iflt(density, scratchpad)", Compare("lt", Entry(6), Entry(1))),
    ("set(2, 3e38)", Set(2, 3.0000000054977558e38)),
    ("set(send_signal, -1)", Set(2, -1.0)),
    ("successd(mf())", Decorator(Status.SUCCESS, Move(3))),
    ("failured(mf())", Decorator(Status.FAILURE, Move(3))),
    ("selm" + "0" * 60 + "63(" + ", ".join(["mf()"] * 63) + ")", Sel((Move(3),) * MAX_ARITY)),
]


@pytest.mark.parametrize("text, tree", ACCEPTED, ids=[plain_id(r[0]) for r in ACCEPTED])
def test_accepted_at_the_edges(text, tree):
    got = parse_tree(text, "x.bt")
    assert got == tree
    assert format_tree(got) == format_tree(tree)  # also the float bits (-0.0)


def _chain(levels: int) -> str:
    return "successd(" * (levels - 1) + "mf()" + ")" * (levels - 1)


def test_depth_limit_is_located_at_the_first_node_too_deep():
    """Nested through the first argument (successd) and after a count (repeat)."""
    parse_tree(_chain(MAX_DEPTH))
    # a leaf's arguments are no level of their own
    parse_tree("successd(" * (MAX_DEPTH - 1) + "set(scratchpad, 1)" + ")" * (MAX_DEPTH - 1))
    assert error_lines(_chain(MAX_DEPTH + 1)) == [
        f"x.bt:1:{9 * MAX_DEPTH + 1}: tree nested deeper than {MAX_DEPTH} levels"]
    deep = "repeat(2, " * MAX_DEPTH + "mf()" + ")" * MAX_DEPTH
    assert error_lines(deep) == [f"x.bt:1:{10 * MAX_DEPTH + 1}: tree nested deeper than {MAX_DEPTH} levels"]
    parse_tree("repeat(2, " * (MAX_DEPTH - 1) + "mf()" + ")" * (MAX_DEPTH - 1))
    lines = "seqm2(mf(),\n" * MAX_DEPTH + "mf()" + ")" * MAX_DEPTH
    assert error_lines(lines) == [f"x.bt:{MAX_DEPTH + 1}:1: tree nested deeper than {MAX_DEPTH} levels"]


# --------------------------------------------------------------------------
# validate(): the same rules and words for trees built in code

M = Move(3)


def _dchain(levels: int):
    t = M
    for _ in range(levels - 1):
        t = Decorator(Status.SUCCESS, t)
    return t


WRITE = "only scratchpad (1) and send_signal (2) are writable"
READ = "cannot be read by a comparison: trees read entries 1..9"
VALIDATE = [
    (Seq((M,)), ["seqm takes 2 to 63 children, got 1"]),
    (Sel((M,) * 64), ["selm takes 2 to 63 children, got 64"]),
    (Seq((M,) * 63), []),
    (Prob((0.5,), (M,)), ["probm takes 2 to 63 children, got 1"]),
    (Prob((0.5, 0.5), (M, M)), ["probm with 2 children takes 1 probability, got 2"]),
    (Prob((), (M, M)), ["probm with 2 children takes 1 probability, got 0"]),
    (Prob((0.5,), (M, M, M)), ["probm with 3 children takes 2 probabilities, got 1"]),
    (Prob((float("nan"),), (M, M)), ["probability must be a finite number, got nan"]),
    (Prob((float("inf"),), (M, M)), ["probability must be a finite number, got inf"]),
    (Prob((-0.0,), (M, M)), []),
    (Prob((0.0, 2.0), (M, M, M)), []),
    (Prob((-1e-30,), (M, M)), ["probability must not be negative, got -1e-30"]),
    (Repeat(0, M), ["repeat count must be 1..255, got 0"]),
    (Repeat(256, M), ["repeat count must be 1..255, got 256"]),
    (Repeat(1, M), []),
    (Repeat(255, M), []),
    (Set(0, 1.0), [f"set cannot write motors: {WRITE}"]),
    (Set(3, 1.0), [f"set cannot write received_signal: {WRITE}"]),
    (Set(9, 1.0), [f"set cannot write delta_dist_nest: {WRITE}"]),
    (Set(10, 1.0), [f"set cannot write 10: {WRITE}"]),
    (Set(-1, 1.0), [f"set cannot write -1: {WRITE}"]),
    (Set(1, float("inf")), ["constant is out of single-precision range"]),
    (Set(2, float("-inf")), ["constant is out of single-precision range"]),
    (Set(1, 3e38), []),
    (Compare("lt", Entry(0), Const(1.0)), [f"entry 0 {READ}"]),
    (Compare("ge", Entry(10), Entry(9)), [f"entry 10 {READ}"]),
    (Compare("ge", Entry(-1), Entry(3)), [f"entry -1 {READ}"]),
    (Compare("ge", Entry(1), Entry(9)), []),
    (Compare("lt", Entry(1), Const(float("inf"))), ["constant is out of single-precision range"]),
    (Compare("lt", Const(float("inf")), Entry(1)), ["constant is out of single-precision range"]),
    (Compare("lt", Const(float("inf")), Const(1.0)), ["comparison of two constants",
                                                      "constant is out of single-precision range"]),
    (Compare("lt", Const(1.0), Entry(0)), [f"entry 0 {READ}"]),
    (_dchain(MAX_DEPTH), []),
    (_dchain(MAX_DEPTH + 1), [f"tree nested deeper than {MAX_DEPTH} levels"]),
    (Seq((_dchain(MAX_DEPTH), M)), [f"tree nested deeper than {MAX_DEPTH} levels"]),
    # every problem, in pre-order
    (Seq((Sel((M,)), Prob((0.5, -1.0), (M, M)), Repeat(0, Set(5, float("nan"))))), [
        "selm takes 2 to 63 children, got 1", "probm with 2 children takes 1 probability, got 2",
        "probability must not be negative, got -1.0", "repeat count must be 1..255, got 0",
        f"set cannot write carrying_food: {WRITE}", "constant is out of single-precision range"]),
]


@pytest.mark.parametrize("tree, messages", VALIDATE, ids=[plain_id(repr(r[0])) for r in VALIDATE])
def test_validate_messages(tree, messages):
    assert validate(tree) == messages


def _replace(tree, index: int, new):
    """`tree` with its pre-order node `index` replaced by new(node)."""
    counter = iter(range(1 << 30))

    def go(n):
        if next(counter) == index:
            return new(n)
        return with_children(n, tuple(go(c) for c in n.children)) if n.children else n

    return go(tree)


BREAKS = [
    lambda n: Seq((n,)),
    lambda n: Sel((n,) * 64),
    lambda n: Prob((-0.5,), (n, M)),
    lambda n: Repeat(0, n),
    lambda n: Repeat(256, n),
    lambda n: Set(5, 1.0),
    lambda n: Set(0, 1.0),
    lambda n: Compare("lt", Entry(0), Const(1.0)),
    lambda n: Compare("ge", Const(2.0), Entry(0)),
]


def test_validate_agrees_with_the_parser_on_random_trees():
    """Random valid trees are valid; a tree with one rule broken somewhere gives
    validate() exactly the message the parser gives for its text."""
    rng = random.Random(14)
    for i in range(200):
        tree = random_tree(rng, max_depth=4)
        assert validate(tree) == []
        broken = _replace(tree, rng.randrange(count_nodes(tree)), BREAKS[i % len(BREAKS)])
        (message,) = validate(broken)
        text = format_tree(broken)
        assert [ln.split(": ", 1)[1] for ln in error_lines(text)] == [message], text


def test_parse_raw_counts_every_line_end_as_the_parser_does():
    """The raw parse (kbt simplify's positions) normalizes line ends: a lone CR or CRLF is one line end."""
    for nl in ("\n", "\r\n", "\r"):
        raw = parse_raw(f"seqm2({nl}  mf(),{nl}{nl}ml())")
        (call,) = raw.children
        name, first, second = call.children
        assert (str(name), name.line, name.column) == ("seqm2", 1, 1)
        assert (first.meta.line, first.meta.column, second.meta.line, second.meta.column) == (2, 3, 4, 1)


def test_any_other_grammar_error_keeps_its_own_words_and_position():
    """lark's other input errors (none seen with kbt's LALR grammar): their text, at their place or 1:1."""
    from lark.exceptions import UnexpectedInput

    from kbt.errors import Problem
    from kbt.parse import _syntax_problem

    err = UnexpectedInput("odd input")
    assert _syntax_problem(err, "mf()") == Problem(1, 1, "odd input")
    err.line, err.column = 2, 3
    assert _syntax_problem(err, "mf()") == Problem(2, 3, "odd input")
    err.line, err.column = 0, 0  # lark's "unknown"
    assert _syntax_problem(err, "mf()") == Problem(1, 1, "odd input")


def test_expected_tokens_unknown_to_the_table_are_shown_by_their_grammar_name():
    from kbt.parse import _describe

    assert _describe({"SEMICOLON"}) == "SEMICOLON"
    assert _describe({"SEMICOLON", "NAME", "RPAR"}) == "')', SEMICOLON or a name"


def test_the_grammar_comes_from_the_package_when_installed_else_from_the_source_tree(tmp_path, monkeypatch):
    from pathlib import Path

    from kbt import parse, treecache

    assert parse.grammar_path() == Path(parse.__file__).resolve().parent.parent / "grammars" / "kbt.lark"
    tmp_path = tmp_path.resolve()  # (grammar_file resolves the source tree's folder)
    package = tmp_path / "site" / "kbt"  # a package folder of its own: installed, or beside a source tree
    package.mkdir(parents=True)
    monkeypatch.setattr(treecache, "__file__", str(package / "treecache.py"))
    source = tmp_path / "site" / "grammars" / "kbt.lark"
    packaged = package / "grammars" / "kbt.lark"
    assert parse.grammar_path() == source  # not packaged here
    packaged.parent.mkdir()
    packaged.write_text("start: call\n")
    assert parse.grammar_path() == packaged
    assert isinstance(parse.grammar_path(), Path)
    assert treecache.grammar_file() == str(packaged)


def test_parse_of_format_is_the_tree_in_both_styles():
    """Round trips over random trees (the mutation runs' fast stand-in for test_language's
    2000-tree version; scripts/mutation.py)."""
    rng = random.Random(2027)
    for _ in range(250):
        depth = rng.randint(1, 6)
        tree = random_tree(rng, max_depth=depth, max_arity=9 if depth <= 3 else 4)
        for compact in (False, True):
            text = format_tree(tree, compact=compact)
            back = parse_tree(text)
            assert back == tree, text
            assert format_tree(back, compact=compact) == text


def test_errors_without_a_source_name_are_located_in_string():
    with pytest.raises(TreeError) as info:
        parse_tree("mf(")
    assert str(info.value).splitlines()[0].startswith("<string>:1:4: unexpected end of file")
