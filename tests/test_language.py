"""The tree language: parsing, validation errors, canonical formatting."""

from __future__ import annotations

import random
import re
from pathlib import Path

import pytest

from kbt.errors import TreeError
from kbt.format import format_number, format_tree
from kbt.nodes import (
    MAX_ARITY,
    Compare,
    Const,
    Entry,
    Fixed,
    Move,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    f32,
    node_name,
    walk,
)
from kbt.parse import MAX_DEPTH, parse_tree, validate
from kbt.randtree import random_tree

TREES = Path(__file__).resolve().parent.parent / "trees"
LOCATED = re.compile(r"^x\.bt:(\d+):(\d+): (.+)$")


def errors_of(text: str) -> list[tuple[int, int, str]]:
    with pytest.raises(TreeError) as info:
        parse_tree(text, "x.bt")
    lines = str(info.value).splitlines()
    located = [LOCATED.match(ln) for ln in lines]
    found = [(int(m[1]), int(m[2]), m[3]) for m in located if m]
    assert found, str(info.value)
    return found


# (text, line, col, words the message must contain)
MALFORMED = [
    ("", 1, 1, "no tree"),
    ("   \n\n", 1, 1, "no tree"),
    ("# only a comment\n", 1, 17, "no tree"),
    ("seqm2(mf(), ml()", 1, 17, "end of file"),
    ("seqm2(mf(),\n", 1, 12, "end of file"),
    ("seqm2(mf() ml())", 1, 12, "unexpected 'ml'"),
    ("mf())", 1, 5, "unexpected ')'"),
    ("mf() mf()", 1, 6, "unexpected 'mf'"),
    ("seqm2(mf(), @)", 1, 13, "unexpected character '@'"),
    ("\x00\x01\x02", 1, 1, "unexpected character"),
    ("seqx(mf(), ml())", 1, 1, "unknown node 'seqx'"),
    ("seqm3(mf(), ml())", 1, 1, "seqm3 takes 3 children, got 2"),
    ("seqm1(mf())", 1, 1, "2 to 63 children"),
    ("seqm(mf())", 1, 1, "2 to 63 children"),
    ("seqm2(mf, ml())", 1, 7, "did you mean mf()"),
    ("mf(1)", 1, 1, "mf takes the form mf()"),
    ("repeat(mf())", 1, 1, "repeat takes the form"),
    ("repeat(0, mf())", 1, 8, "1..255"),
    ("repeat(256, mf())", 1, 8, "1..255"),
    ("repeat(2.5, mf())", 1, 8, "whole number"),
    ("probm2(-0.5, mf(), ml())", 1, 8, "not be negative"),
    ("probm3(0.5, mf(), ml(), mr())", 1, 1, "takes 2 probabilities"),
    ("probm2(0.5, 0.5, mf(), ml())", 1, 1, "takes 1 probability"),
    ("set(detected_food, 1)", 1, 5, "cannot write detected_food"),
    ("set(motors, 1)", 1, 5, "cannot write motors"),
    ("set(scratchpad, send_signal)", 1, 17, "expected a constant, got blackboard entry"),
    ("ifltcon(detected_food, scratchpad)", 1, 24, "expected a constant"),
    ("ifltvar(detected_food, 0.5)", 1, 24, "expected a blackboard entry"),
    ("ifltvar(10, density)", 1, 9, "expected a blackboard entry"),
    ("ifltvar(motors, density)", 1, 9, "cannot be read"),
    ("ifltvar(foo, density)", 1, 9, "unknown blackboard entry 'foo'"),
    ("ifltvar(densty, density)", 1, 9, "did you mean 'density'"),
    ("ifge(0, 1)", 1, 1, "two constants"),
    ("ifgecon(density, 1e40)", 1, 18, "single-precision range"),
    ("selm2(\n  mf(),\n  seqm2(ml(), bogus()))", 3, 15, "unknown node 'bogus'"),
]


@pytest.mark.parametrize("text,line,col,words", MALFORMED, ids=[m[3] for m in MALFORMED])
def test_malformed_input_is_located(text, line, col, words):
    found = errors_of(text)
    assert any((ln, c) == (line, col) and words in msg for ln, c, msg in found), found


def test_every_problem_is_reported_not_just_the_first():
    found = errors_of("seqm2(repeat(0, mf()), set(density, 2), ifltvar(foo, bar))")
    messages = " | ".join(m for _, _, m in found)
    for words in ("1..255", "cannot write density", "'foo'", "'bar'"):
        assert words in messages


def test_error_shows_the_line_and_a_caret_under_the_column():
    with pytest.raises(TreeError) as info:
        parse_tree("selm2(\n    mf(),\n    seqm2(ml(), bogus()))\n", "t.bt")
    text = str(info.value).splitlines()
    assert text[0].startswith("t.bt:3:17: unknown node 'bogus'")
    assert text[1] == "        seqm2(ml(), bogus()))"
    assert text[2].index("^") == text[1].index("bogus")


@pytest.mark.parametrize("levels", [MAX_DEPTH + 1, 10_000])
def test_very_deep_nesting_is_an_error_not_a_crash(levels):
    text = "seqm2(" * levels + "mf(), mf()" + ")" * levels
    found = errors_of(text)
    assert any(f"deeper than {MAX_DEPTH}" in m for _, _, m in found)


def test_deepest_allowed_tree_parses():
    text = "successd(" * (MAX_DEPTH - 1) + "mf()" + ")" * (MAX_DEPTH - 1)
    assert parse_tree(text) is not None


def test_unbalanced_deep_text_is_an_error():
    errors_of("(" * 10_000)
    errors_of("seqm2(" * 10_000)


def test_every_truncation_of_the_example_trees_is_an_error_or_a_tree():
    # Cutting a file anywhere must give a located error (or, rarely, a
    # complete smaller tree), never another exception.
    for path in sorted(TREES.glob("*.bt")):
        text = path.read_text()
        for cut in range(0, len(text), 3):
            try:
                parse_tree(text[:cut], "x.bt")
            except TreeError as err:
                assert LOCATED.match(str(err).splitlines()[0]), str(err)


def test_random_garbage_never_raises_anything_but_tree_error():
    rng = random.Random(7)
    alphabet = "seqmlrf()0123456789.,-+e# \n\tΔ_abcxyz\x00\xff"
    for _ in range(2000):
        text = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 40)))
        try:
            parse_tree(text)
        except TreeError:
            pass


# --------------------------------------------------------------------------
# Names, aliases, numbers


def test_entries_by_name_paper_name_and_index_are_the_same():
    a = parse_tree("ifltvar(delta_dist_food, scratchpad)")
    b = parse_tree("ifltvar(Δdist_food, 1)")
    c = parse_tree("ifltvar(8, scratchpad)")
    assert a == b == c == Compare("lt", Entry(8), Entry(1))


def test_unsuffixed_composites_are_accepted_and_written_suffixed():
    tree = parse_tree("seqm(mf(), ml(), mr(), mf(), ml())")
    assert format_tree(tree, compact=True) == "seqm5(mf(), ml(), mr(), mf(), ml())\n"
    tree = parse_tree("probm(0.3, 0.2, mf(), ml(), mr())")
    assert node_name(tree) == "probm3" and tree.probs == (f32(0.3), f32(0.2))


def test_generic_comparisons_print_as_primitives_when_one_fits():
    assert format_tree(parse_tree("ifge(density, 0.5)"), compact=True) == "ifgecon(density, 0.5)\n"
    assert format_tree(parse_tree("iflt(density, scratchpad)"), compact=True) == "ifltvar(density, scratchpad)\n"
    assert format_tree(parse_tree("ifge(0, detected_food)"), compact=True) == "ifge(0.0, detected_food)\n"
    assert parse_tree("ifge(0, detected_food)") == Compare("ge", Const(0.0), Entry(4))


def test_comments_and_whitespace_anywhere_between_tokens():
    text = "# header\nseqm2 ( # open\n  mf ( ) , # first\n\n\tml()  # second\n)  # end\n"
    assert parse_tree(text) == Seq((Move(3), Move(1)))


def test_constants_take_signs_exponents_and_round_to_single_precision():
    tree = parse_tree("seqm3(set(scratchpad, -1.5e-3), set(send_signal, +.25), ifgecon(density, 3.))")
    values = [n.value if isinstance(n, Set) else n.right.value for n in tree.children]
    assert values == [f32(-1.5e-3), 0.25, 3.0]
    assert parse_tree("ifltcon(density, 0.1)").right.value == f32(0.1) != 0.1


def test_trailing_comma_is_accepted():
    assert parse_tree("seqm2(mf(), ml(),)") == Seq((Move(3), Move(1)))


def test_parser_tags_probm_nodes_in_preorder():
    tree = parse_tree("probm2(0.5, probm2(0.1, mf(), ml()), probm2(0.2, mr(), mf()))")
    assert [n.tag for n in walk(tree) if isinstance(n, Prob)] == [0, 1, 2]


def test_validate_checks_trees_built_in_code():
    assert validate(Seq((Move(3), Fixed(Status.SUCCESS)))) == []
    bad = Seq((Repeat(0, Move(3)), Set(5, 1.0), Compare("lt", Const(1.0), Const(2.0)),
               Prob((-1.0,), (Move(1), Move(2)))))
    problems = " | ".join(validate(bad))
    for words in ("1..255", "cannot write carrying_food", "two constants", "not be negative"):
        assert words in problems
    assert validate(Seq((Move(3),)))  # a one-child sequence is not valid


# --------------------------------------------------------------------------
# Properties over random trees


@pytest.mark.parametrize("compact", [False, True])
def test_parse_of_format_is_identity_and_format_is_idempotent(compact):
    rng = random.Random(2016)
    for _ in range(2000):
        depth = rng.randint(1, 7)
        tree = random_tree(rng, max_depth=depth, max_arity=9 if depth <= 3 else 4)
        text = format_tree(tree, compact=compact)
        again = parse_tree(text)
        assert again == tree, text
        assert format_tree(again, compact=compact) == text


def test_both_styles_describe_the_same_tree():
    rng = random.Random(5)
    for _ in range(500):
        tree = random_tree(rng)
        assert parse_tree(format_tree(tree)) == parse_tree(format_tree(tree, compact=True))


def test_format_number_round_trips_every_single_precision_value():
    import numpy as np

    rng = np.random.default_rng(3)
    bits = rng.integers(0, 2**32, 20000, dtype=np.uint64).astype(np.uint32)
    values = bits.view(np.float32)
    for v in values[np.isfinite(values)]:
        assert f32(float(format_number(float(v)))) == float(v), (v, format_number(float(v)))


def test_indented_style_is_the_papers_layout():
    tree = parse_tree("selm2(seqm2(mf(), ml()), repeat(5, ifltcon(delta_dist_nest, -0.058530)))")
    assert format_tree(tree) == (
        "selm2(\n"
        "    seqm2(\n"
        "        mf(),\n"
        "        ml()),\n"
        "    repeat(5,\n"
        "        ifltcon(delta_dist_nest, -0.05853)))\n"
    )


# --------------------------------------------------------------------------
# Limits: each bounded field on, below and above its bounds


def _composite(kind: str, n: int, suffix: bool) -> str:
    kids = ", ".join(["mf()", "ml()", "mr()"][i % 3] for i in range(n))
    probs = "".join(f"{1 / (n + 1):.4f}, " for _ in range(n - 1)) if kind == "probm" else ""
    return f"{kind}{n if suffix else ''}({probs}{kids})"


@pytest.mark.parametrize("kind", ["seqm", "selm", "probm"])
@pytest.mark.parametrize("n", [1, 2, 3, MAX_ARITY - 1, MAX_ARITY, MAX_ARITY + 1, MAX_ARITY + 2, 127])
@pytest.mark.parametrize("suffix", [True, False])
def test_composite_arity_limits(kind, n, suffix):
    text = _composite(kind, n, suffix)
    if kind == "probm" and n == 1:
        return  # probm1 has no probability list to speak of: covered by seqm/selm
    if 2 <= n <= MAX_ARITY:
        tree = parse_tree(text)
        assert len(tree.children) == n and validate(tree) == []
        assert parse_tree(format_tree(tree)) == tree == parse_tree(format_tree(tree, True))
    else:
        (_, _, msg), *_ = errors_of(text)
        assert f"2 to {MAX_ARITY} children, got {n}" in msg


@pytest.mark.parametrize("n", [0, 1, 2, MAX_ARITY, MAX_ARITY + 1])
def test_validate_arity_limits_of_trees_built_in_code(n):
    for cls in (Seq, Sel):
        problems = validate(cls((Move(3),) * n))
        assert (problems == []) == (2 <= n <= MAX_ARITY), (cls, n, problems)
    if n >= 1:
        problems = validate(Prob((0.1,) * (n - 1), (Move(3),) * n))
        assert (problems == []) == (2 <= n <= MAX_ARITY), ("probm", n, problems)


@pytest.mark.parametrize("count,ok", [(0, False), (1, True), (2, True), (254, True), (255, True), (256, False)])
def test_repeat_count_limits(count, ok):
    text = f"repeat({count}, mf())"
    if ok:
        assert parse_tree(text) == Repeat(count, Move(3))
        assert validate(Repeat(count, Move(3))) == []
    else:
        assert "1..255" in errors_of(text)[0][2]
        assert validate(Repeat(count, Move(3))) != []


@pytest.mark.parametrize("index", range(-1, 12))
def test_entry_index_limits(index):
    text = f"ifltvar({index}, density)"
    if 1 <= index <= 9:
        assert parse_tree(text) == Compare("lt", Entry(index), Entry(6))
    else:
        errors_of(text)
    for w in range(-1, 12):
        t = f"set({w}, 1)"
        if w in (1, 2):
            assert parse_tree(t) == Set(w, 1.0)
        else:
            errors_of(t)


# Every node's usage line, word for word (REFERENCE section 1 and the README's
# language section); found by mutation testing, which changed them unnoticed.
FORMS = [
    ("repeat(mf())", "repeat takes the form repeat(count, child), got 0 arguments"),
    ("successd(1)", "successd takes the form successd(child), got 1 argument and 0 children"),
    ("failured()", "failured takes the form failured(child), got 0 children"),
    ("successl(mf())", "successl takes the form successl(), got 1 child"),
    ("failurel(mf(), ml())", "failurel takes the form failurel(), got 2 children"),
    ("mf(1)", "mf takes the form mf(), got 1 argument"),
    ("ml(1, 2)", "ml takes the form ml(), got 2 arguments"),
    ("mr(mf())", "mr takes the form mr(), got 1 child"),
    ("set(1)", "set takes the form set(entry, constant), got 1 argument"),
    ("ifltvar(1)", "ifltvar takes the form ifltvar(entry, entry), got 1 argument"),
    ("ifgevar()", "ifgevar takes the form ifgevar(entry, entry), got 0 arguments"),
    ("ifltcon(density)", "ifltcon takes the form ifltcon(entry, constant), got 1 argument"),
    ("ifgecon()", "ifgecon takes the form ifgecon(entry, constant), got 0 arguments"),
    ("iflt(1)", "iflt takes the form iflt(a, b), got 1 argument"),
    ("ifge(1, 2, 3)", "ifge takes the form ifge(a, b), got 3 arguments"),
    ("seqm2(1, mf())", "seqm2 takes only child nodes, not constant 1"),
    ("probm2(mf(), ml())", "probm2 with 2 children takes 1 probability before them, got 0"),
    ("probm2(0.5, 0.5)", "probm2 takes 2 children, got 0"),
]


@pytest.mark.parametrize("text, message", FORMS, ids=[f[0] for f in FORMS])
def test_usage_messages_name_the_exact_form(text, message):
    assert message in [m for _, _, m in errors_of(text)], errors_of(text)


def test_usage_forms_of_the_composites():
    from kbt.nodes import SPEC_BY_NAME
    from kbt.parse import signature

    assert signature(SPEC_BY_NAME["seqm"]) == "seqmN(child0, ..., childN-1)"
    assert signature(SPEC_BY_NAME["selm"]) == "selmN(child0, ..., childN-1)"
    assert signature(SPEC_BY_NAME["probm"]) == "probmN(p0, ..., pN-2, child0, ..., childN-1)"
    assert "did you mean 'density'" in errors_of("ifltvar(densty, density)")[0][2]
    assert "did you mean" not in errors_of("ifltvar(zzzzzzzz, density)")[0][2]


# The canonical spelling of numbers, pinned at the switch between fixed and
# scientific notation (1e7; no single-precision value is exactly 1e-4) and in
# the exponent's form: `kbt fmt --check` depends on it never drifting.
NUMBER_TEXT = [
    (10000000.0, "1e7"), (9999999.0, "9999999.0"), (15000000.0, "1.5e7"), (1e-5, "1e-5"),
    (2.5e-5, "2.5e-5"), (0.0001220703125, "0.00012207031"), (3e38, "3e38"), (-1e-8, "-1e-8"),
    (1e20, "1e20"), (0.5, "0.5"), (1.0, "1.0"), (100.0, "100.0"), (0.0, "0.0"), (-0.05853, "-0.05853"),
]


@pytest.mark.parametrize("value, text", NUMBER_TEXT)
def test_number_spelling_at_the_notation_switch(value, text):
    assert format_number(f32(value)) == text
    assert f32(float(text)) == f32(value)


# Syntax errors and validate(), word for word (found by mutation testing: the
# located tests above check only a few words of each).
SYNTAX = [
    ("seqm2(mf(), ml()", "x.bt:1:17: unexpected end of file: the tree is incomplete (expected ')' or ',')"),
    ("seqm2(mf() ml())", "x.bt:1:12: unexpected 'ml', expected ')' or ','"),
    ("mf())", "x.bt:1:5: unexpected ')', expected end of file"),
    ("seqm2(mf(), @)", "x.bt:1:13: unexpected character '@'"),
    ("seqm2(,)", "x.bt:1:7: unexpected ',', expected ')', a name or a number"),
    ("ifltcon(density 0.5)", "x.bt:1:17: unexpected '0.5', expected '(', ')' or ','"),
    ("(", "x.bt:1:1: unexpected '(', expected a name"),
    ("mf() mf()", "x.bt:1:6: unexpected 'mf', expected end of file"),
    ("seqm2(mf, ml())", "x.bt:1:7: seqm2 takes only child nodes, not name mf (did you mean mf()?)"),
]


@pytest.mark.parametrize("text, message", SYNTAX, ids=[s[0] for s in SYNTAX])
def test_syntax_errors_word_for_word(text, message):
    with pytest.raises(TreeError) as info:
        parse_tree(text, "x.bt")
    assert str(info.value).splitlines()[0] == message


def test_validate_messages_word_for_word():
    assert validate(Seq((Move(3),))) == ["seqm takes 2 to 63 children, got 1"]
    assert validate(Sel((Move(3),) * 64)) == ["selm takes 2 to 63 children, got 64"]
    assert validate(Compare("lt", Entry(0), Const(1.0))) == [
        "entry 0 cannot be read by a comparison: trees read entries 1..9"]
    assert validate(Set(3, 1.0)) == [
        "set cannot write received_signal: only scratchpad (1) and send_signal (2) are writable"]
    assert validate(Prob((-0.5,), (Move(3), Move(1)))) == ["probability must not be negative, got -0.5"]
    assert validate(Repeat(0, Move(3))) == ["repeat count must be 1..255, got 0"]
    assert validate(Compare("lt", Const(1.0), Const(2.0))) == ["comparison of two constants"]
    assert validate(Seq((Set(3, 1.0), Repeat(0, Move(3))))) == [
        "set cannot write received_signal: only scratchpad (1) and send_signal (2) are writable",
        "repeat count must be 1..255, got 0"]
