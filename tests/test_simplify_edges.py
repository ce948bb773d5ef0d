"""Edge cases of the simplifier that mutation testing found untested.

Each test pins one boundary or one branch whose wrong version still gave
plausible output elsewhere: the arity limit of a flattened node, a probm
keeping its draw stream when it loses a child, the size guard's choice of
operands, ranges assumed only when asked, the source named in errors.
"""

from __future__ import annotations

import warnings

import pytest

from kbt.errors import TreeError
from kbt.format import format_tree
from kbt.nodes import MAX_ARITY, Move, Prob, Sel, Seq, tree_bytes, walk
from kbt.parse import parse_tree, validate
from kbt.simplify import explain, explain_text, flatten, simplify
from kbt.simplify.analysis import Analysis, F, R, S, cumulative, describe, reachable_children


@pytest.mark.parametrize("kind", [Seq, Sel])
def test_flatten_stops_at_the_arity_limit(kind):
    # An outer node of k children with an inner one of m: flat, k - 1 + m children.
    def tree(k, m):
        return kind((Move(3),) * (k - 1) + (kind((Move(1),) * m),))

    fits = tree(MAX_ARITY - 1, 2)
    assert flatten(fits) == kind((Move(3),) * (MAX_ARITY - 2) + (Move(1),) * 2)
    assert validate(flatten(fits)) == []
    over = tree(MAX_ARITY - 1, 3)
    assert flatten(over) is over
    assert flatten(tree(2, MAX_ARITY - 1)) == kind((Move(3),) + (Move(1),) * (MAX_ARITY - 1))
    assert flatten(tree(3, MAX_ARITY - 1)) == tree(3, MAX_ARITY - 1)


def test_probm_keeps_its_tag_when_it_loses_a_child():
    # The second probm drops its middle child (probability 0), or its last (the
    # sum passes 1 before it), and moves to pre-order position 0: it must keep
    # reading stream 1.
    tree = Seq((Prob((1.5,), (Move(3), Move(1))), Prob((0.5, 0.0), (Move(1), Move(2), Move(3)))))
    out = simplify(tree)
    assert out == Seq((Move(3), Prob((0.5,), (Move(1), Move(3)))))
    assert [n.tag for n in walk(out) if isinstance(n, Prob)] == [1]
    cut = Seq((Prob((1.5,), (Move(3), Move(1))), Prob((0.5, 0.75), (Move(1), Move(2), Move(3)))))
    assert simplify(cut) == Seq((Move(3), Prob((0.5,), (Move(1), Move(2)))))
    assert [n.tag for n in walk(simplify(cut)) if isinstance(n, Prob)] == [1]


def test_ranges_are_assumed_only_when_asked():
    text = "selm2(ifltcon(density, 0.0), mf())"
    tree = parse_tree(text)
    assert simplify(tree) == tree and explain(tree).tree == tree and explain_text(text).tree == tree
    assert explain(tree).assumptions == () and explain_text(text).assumptions == ()
    assert simplify(tree, True) == explain(tree, True).tree == explain_text(text, "x", True).tree == Move(3)


def test_explain_text_names_its_source_in_errors():
    with pytest.raises(TreeError) as e:
        explain_text("seqm2(mf())")
    assert str(e.value).startswith("<string>:1:1: ")
    with pytest.raises(TreeError) as e:
        explain_text("seqm2(mf())", "my.bt")
    assert str(e.value).startswith("my.bt:1:1: ")


def _guard(original: str, entry: str, compare: str, written: str) -> str:
    return (f"{compare} is written {written} ({entry} is always 0): the constant costs 3 bytes more, "
            f"and the result must not be larger than the original ({tree_bytes(parse_tree(original))} bytes)")


# (tree, simplified, the rules that fired with the original node they name, the size guard's reasons)
SIZE_CASES = [
    # Two constants (+6 bytes) and a flatten (-5): one byte over, so one constant goes back.
    ("seqm2(ifgevar(density, send_signal), seqm2(ifgevar(delta_density, scratchpad), mf()))",
     "seqm3(ifgevar(density, send_signal), ifgecon(delta_density, 0.0), mf())",
     [("constant_entries", 1), ("constant_entries", 3), ("flatten", 2), ("size_guard", 1)],
     [("send_signal", "ifgecon(density, 0.0)", "ifgevar(density, send_signal)")]),
    # send_signal is set, so only scratchpad is always 0; the set (not a comparison) comes first.
    ("seqm3(set(send_signal, 1.0), ifgevar(density, scratchpad), mf())",
     "seqm3(set(send_signal, 1.0), ifgevar(density, scratchpad), mf())",
     [("constant_entries", 2), ("size_guard", 2)],
     [("scratchpad", "ifgecon(density, 0.0)", "ifgevar(density, scratchpad)")]),
    # A comparison with no zero constant is left alone, and so are the leaves after the guard is done.
    ("seqm4(ifgecon(density, 0.5), ifgevar(density, send_signal), mf(), ifgecon(delta_density, 0.0))",
     "seqm4(ifgecon(density, 0.5), ifgevar(density, send_signal), mf(), ifgecon(delta_density, 0.0))",
     [("constant_entries", 2), ("size_guard", 2)],
     [("send_signal", "ifgecon(density, 0.0)", "ifgevar(density, send_signal)")]),
    # A constant 0 of the original, first in pre-order, takes the first always-0 entry.
    ("seqm2(ifgecon(detected_food, 0.0), ifgevar(density, send_signal))",
     "seqm2(ifgevar(detected_food, scratchpad), ifgecon(density, 0.0))",
     [("constant_entries", 2), ("size_guard", 1)],
     [("scratchpad", "ifgecon(detected_food, 0.0)", "ifgevar(detected_food, scratchpad)")]),
    # Exactly the original size (two constants, +6; a repeat(1, ...) gone, -6): nothing to do.
    ("seqm2(ifgevar(density, send_signal), repeat(1, ifgevar(delta_density, scratchpad)))",
     "seqm2(ifgecon(density, 0.0), ifgecon(delta_density, 0.0))",
     [("constant_entries", 1), ("constant_entries", 3), ("repeats", 2)], []),
]


@pytest.mark.parametrize("text, simplified, fired, guarded", SIZE_CASES)
def test_size_guard(text, simplified, fired, guarded):
    result = explain_text(text)
    assert format_tree(result.tree, compact=True) == simplified + "\n"
    assert [(r.rule, r.node) for r in result.rewrites] == fired
    assert [r.reason for r in result.rewrites if r.rule == "size_guard"] == [_guard(text, *g) for g in guarded]
    assert tree_bytes(result.tree) <= tree_bytes(parse_tree(text))


def test_an_lt_then_a_ge_of_the_same_operands_is_known():
    result = explain_text("seqm3(ifltcon(density, 0.5), ifgecon(density, 0.5), mf())")
    assert result.tree == parse_tree("failurel()")
    assert result.rewrites[0].reason == (
        "ifltcon(density, 0.5) succeeded earlier in this seqm3 in the same tick and nothing in between "
        "writes what it reads, so ifgecon(density, 0.5) here always fails: failurel()")


def test_probm_drops_a_zero_first_child_before_cutting_the_tail():
    # Child 0 adds nothing to the running sum, which passes 1 before child 2:
    # the zero term goes first (it is judged on the sum before it, 0), then the tail.
    result = explain_text("probm3(0.0, 1.5, mf(), ml(), mr())")
    assert result.tree == parse_tree("ml()")
    assert [r.reason for r in result.rewrites] == [
        "mf() in probm3 has probability 0.0: never chosen",
        ("the probabilities of probm2 sum to 1.5 > 1 before child 2, so its last child can never be chosen; "
         "probm2 is left with one child, which replaces it (its draws are no longer used)")]


def test_probm_drops_a_child_after_a_sum_of_exactly_one():
    # After a sum of exactly 1, a zero term changes nothing: that child is never
    # chosen, but the next one is (draws that round to 1.0).
    result = explain_text("probm3(1.0, 0.0, mf(), ml(), mr())")
    assert result.tree == parse_tree("probm2(1.0, mf(), mr())")
    assert [r.reason for r in result.rewrites] == ["ml() in probm3 has probability 0.0: never chosen"]


def test_a_probm_whose_children_never_succeed_never_succeeds():
    text = "seqm2(probm2(0.5, failurel(), failured(mf())), ml())"
    tree = parse_tree(text)
    assert Analysis(tree).info(tree.children[0]).can == F | R
    result = explain_text(text)
    assert result.tree == tree.children[0]
    assert [r.reason for r in result.rewrites] == [
        ("probm2(0.5, failurel(), failured(mf())) never succeeds, so the child after it in seqm2 is never "
         "ticked; seqm2 is left with one child, which replaces it")]


def test_describe_shortens_past_sixty_characters():
    sixty = parse_tree("seqm2(ifgecon(density, 0.5), ifltcon(delta_dist_food, 0.25))")
    sixty_one = parse_tree("seqm2(ifgecon(density, 0.5), ifltcon(delta_dist_food, 0.125))")
    assert len(format_tree(sixty, compact=True).rstrip("\n")) == 60
    assert describe(sixty) == "seqm2(ifgecon(density, 0.5), ifltcon(delta_dist_food, 0.25))"
    assert describe(sixty_one) == "seqm2(...)"


def test_probm_sums_past_single_precision_do_not_warn():
    # 3e38 + 3e38 overflows float32 to inf (as on the robot); the analysis must
    # not raise numpy's overflow warning (an error under pytest's filterwarnings).
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cumulative((3e38, 3e38))[-1] == float("inf")
        assert reachable_children((3e38, 3e38, 1.0)) == [True, False, False, False]
        assert simplify(parse_tree("probm3(3e38, 3e38, mf(), ml(), mr())")) == Move(3)


def test_repeat_once_never_runs_more_than_its_child():
    tree = parse_tree("successd(repeat(1, ifgecon(density, 0.5)))")
    an = Analysis(tree)
    assert an.info(tree.child).can == S | F  # repeat(1, c) is c
    assert an.info(parse_tree("repeat(2, ifgecon(density, 0.5))")).can == S | F | R
    result = explain(tree)
    assert result.tree == parse_tree("successl()")
    assert [(r.rule, r.reason) for r in result.rewrites] == [
        ("decorators", ("successd ignores the status of repeat(1, ifgecon(density, 0.5)), which never returns "
                        "RUNNING and does nothing, so it is successl()"))]


def test_an_unknown_node_is_a_type_error_naming_it():
    with pytest.raises(TypeError, match="unknown node 'not a node'"):
        Analysis(Move(3)).info("not a node")
