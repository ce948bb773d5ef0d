"""Property tests with hypothesis, where a generator that shrinks adds power:
trees whose every field ranges over its whole domain (every single-precision
constant and probability, arities 2..63, repeat counts 1..255, every entry),
and sensor inputs over every finite single-precision value.

Derandomized (the same examples every run, as CI needs) and without an
example database (nothing written into the checkout).
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kbt.format import format_number, format_tree
from kbt.nodes import (
    MAX_ARITY,
    WRITABLE,
    Compare,
    Const,
    Decorator,
    Entry,
    Fixed,
    Move,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    tag_probms,
)
from kbt.parse import parse_tree, validate

SETTINGS = settings(derandomize=True, database=None, deadline=None, max_examples=150,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

f32s = st.floats(width=32, allow_nan=False, allow_infinity=False)
probs = st.floats(min_value=0.0, width=32, allow_nan=False, allow_infinity=False)
entries = st.integers(1, 9).map(Entry)
operands = st.one_of(entries, f32s.map(Const))


@st.composite
def compares(draw):
    left, right = draw(operands), draw(operands)
    if isinstance(left, Const) and isinstance(right, Const):
        right = draw(entries)
    return Compare(draw(st.sampled_from(("lt", "ge"))), left, right)


leaves = st.one_of(
    st.sampled_from((1, 2, 3)).map(Move),
    st.sampled_from((Status.SUCCESS, Status.FAILURE)).map(Fixed),
    st.builds(Set, st.sampled_from(WRITABLE), f32s),
    compares(),
)


def _extend(children):
    lists = st.lists(children, min_size=2, max_size=MAX_ARITY)
    return st.one_of(
        lists.map(lambda k: Seq(tuple(k))),
        lists.map(lambda k: Sel(tuple(k))),
        lists.flatmap(lambda k: st.lists(probs, min_size=len(k) - 1, max_size=len(k) - 1)
                      .map(lambda p: Prob(tuple(p), tuple(k)))),
        st.builds(Repeat, st.integers(1, 255), children),
        st.builds(Decorator, st.sampled_from((Status.SUCCESS, Status.FAILURE)), children),
    )


trees = st.recursive(leaves, _extend, max_leaves=40).map(tag_probms)


@SETTINGS
@given(trees, st.booleans())
def test_format_then_parse_is_the_identity_on_every_field_value(tree, compact):
    assert validate(tree) == []
    text = format_tree(tree, compact)
    again = parse_tree(text)
    assert again == tree, text
    assert format_tree(again, compact) == text


@settings(derandomize=True, database=None, deadline=None, max_examples=1500)
@given(f32s)
def test_format_number_is_the_shortest_text_that_reads_back(x):
    text = format_number(x)
    assert float(np.float32(float(text))) == x
    # No decimal with one significant digit fewer reads back as x (the nearest
    # such decimal is the one to try: if any is in x's rounding interval, it is).
    digits = text.split("e")[0].lstrip("-").replace(".", "").strip("0")
    if len(digits) > 1:
        shorter = f"{x:.{len(digits) - 2}e}"
        assert float(np.float32(float(shorter))) != x, (x, text, shorter)


@settings(derandomize=True, database=None, deadline=None, max_examples=80,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6), st.lists(st.lists(f32s, min_size=7, max_size=7), min_size=1, max_size=40))
def test_simplify_is_exact_for_inputs_anywhere_in_single_precision(seed, rows):
    """The guarantee is for any finite inputs: hypothesis draws them from the
    whole single-precision range (and shrinks a counterexample to its core)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_simplify_support import draw_table, random_case, same_behaviour

    from kbt.simplify import simplify

    tree = random_case(seed)
    inputs = np.array(rows, dtype=np.float32)
    draws = draw_table(tree, len(rows), np.random.default_rng(seed))
    assert same_behaviour(tree, simplify(tree), inputs, draws) is None
