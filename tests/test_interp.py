"""Tick-by-tick scenarios pinning the reference interpreter to REFERENCE section 1.

Each scenario is a small tree of scripted leaves and the expected
(status, motors) per tick, written beside it.
"""

from __future__ import annotations

import pytest

from kbt.interp import Interpreter, choose
from kbt.nodes import N_ENTRIES, Status, f32
from kbt.parse import parse_tree

S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING
OFF, LEFT, RIGHT, FWD = 0, 1, 2, 3


def run(text: str, ticks: int, inputs=None, draws=None):
    """Tick a tree; inputs: per-tick dict {entry: value}; draws: list consumed in order."""
    interp = Interpreter(parse_tree(text))
    bb = [0.0] * N_ENTRIES
    draws = list(draws or [])
    used: list[int] = []

    def draw(key: int) -> float:
        used.append(key)
        return draws.pop(0)

    out = []
    for t in range(ticks):
        for k, v in (inputs[t] if inputs else {}).items():
            bb[k] = f32(v)  # blackboard values are single precision
        status = interp.tick(bb, draw)
        out.append((status, int(bb[0])))
    return out, bb, used


def test_seqm_resumes_at_running_child_without_reticking_earlier_ones():
    # Tick 1: mf succeeds, ml is a second move -> RUNNING. Tick 2 resumes at ml
    # (mf is not re-ticked), then mr is the second move -> RUNNING. Tick 3: mr.
    out, _, _ = run("seqm3(mf(), ml(), mr())", 4)
    assert out == [(R, FWD), (R, LEFT), (S, RIGHT), (R, FWD)]


def test_seqm_failure_resets_to_first_child():
    # detected_food (4) is 0 on tick 2, so the sequence fails and restarts.
    inputs = [{4: 1.0}, {4: 0.0}, {4: 1.0}]
    out, _, _ = run("seqm3(mf(), ifgecon(detected_food, 0.5), ml())", 3, inputs)
    # tick1: mf S, if S, ml RUNNING (second move). tick2: ml S -> seq S.
    # tick3: restart: mf S, if S, ml RUNNING.
    assert out == [(R, FWD), (S, LEFT), (R, FWD)]
    inputs = [{4: 0.0}, {4: 1.0}]
    out, _, _ = run("seqm2(ifgecon(detected_food, 0.5), mf())", 2, inputs)
    assert out == [(F, OFF), (S, FWD)]


def test_selm_memory_and_dual_statuses():
    # failurel fails, ml runs on the next tick (mf took this tick's motors).
    out, _, _ = run("seqm2(mf(), selm3(failurel(), ml(), mr()))", 3)
    assert out == [(R, FWD), (S, LEFT), (R, FWD)]
    out, _, _ = run("selm2(failurel(), failurel())", 1)
    assert out == [(F, OFF)]
    out, _, _ = run("selm2(successl(), mf())", 1)
    assert out == [(S, OFF)]


def test_second_move_in_a_tick_runs_on_the_next_tick():
    out, _, _ = run("seqm2(mf(), mf())", 3)
    assert out == [(R, FWD), (S, FWD), (R, FWD)]


def test_motors_are_zeroed_before_every_tick():
    out, _, _ = run("selm2(ifgecon(detected_food, 0.5), mf())", 2, [{4: 0.0}, {4: 1.0}])
    assert out == [(S, FWD), (S, OFF)]


def test_repeat_takes_one_tick_per_success():
    out, _, _ = run("repeat(3, successl())", 7)
    assert [s for s, _ in out] == [R, R, S, R, R, S, R]


def test_repeat_counts_successes_not_ticks_of_a_running_child():
    # The child seqm2(mf(), mf()) needs two ticks per success.
    out, _, _ = run("repeat(2, seqm2(mf(), mf()))", 5)
    assert [s for s, _ in out] == [R, R, R, S, R]


def test_repeat_failure_resets_the_counter():
    inputs = [{4: 1}, {4: 0}, {4: 1}, {4: 1}]
    out, _, _ = run("repeat(2, ifgecon(detected_food, 0.5))", 4, inputs)
    assert [s for s, _ in out] == [R, F, R, S]


def test_decorators_pass_running_and_force_the_rest():
    out, _, _ = run("seqm2(mf(), failured(mf()))", 2)
    assert out == [(R, FWD), (F, FWD)]
    out, _, _ = run("successd(failurel())", 1)
    assert out == [(S, OFF)]


def test_probm_chooses_by_unnormalised_cumulative_sum():
    # probs 0.2, 0.5: r < 0.2 -> child 0; r < 0.7 -> child 1; else child 2.
    for r, motor in ((0.1, FWD), (0.2, LEFT), (0.69, LEFT), (0.7, RIGHT), (0.99, RIGHT)):
        out, _, used = run("probm3(0.2, 0.5, mf(), ml(), mr())", 1, draws=[r])
        assert out == [(S, motor)] and used == [0]
    # Probabilities reaching 1 early make later children unreachable.
    out, _, _ = run("probm3(0.6, 0.6, mf(), ml(), mr())", 1, draws=[0.999])
    assert out == [(S, LEFT)]


def test_probm_remembers_a_running_child_without_drawing_again():
    out, _, used = run("probm2(0.5, seqm2(mf(), ml()), mr())", 3, draws=[0.1, 0.9])
    # tick1 draws 0.1 -> child 0, which runs; tick2 continues it (no draw);
    # tick3 draws 0.9 -> child 1.
    assert out == [(R, FWD), (S, LEFT), (S, RIGHT)]
    assert used == [0, 0]


def test_probm_draw_streams_are_keyed_by_tag():
    _, _, used = run("seqm2(probm2(0.5, mf(), ml()), probm2(0.5, mr(), mr()))", 2, draws=[0.1, 0.1] * 2)
    # tick1: first probm draws (key 0), mf; second probm draws (key 1), mr runs.
    # tick2: the second probm continues its running child without a draw;
    # the sequence then succeeds.
    assert used == [0, 1]


def test_set_persists_across_ticks_and_is_read_back():
    text = "selm2(seqm2(ifltcon(scratchpad, 0.5), set(scratchpad, 1)), mf())"
    out, bb, _ = run(text, 3)
    assert out == [(S, OFF), (S, FWD), (S, FWD)]
    assert bb[1] == 1.0


def test_comparisons_are_exact_on_ties():
    text = "seqm2(ifgecon(density, 0.1), mf())"
    out, _, _ = run(text, 1, [{6: 0.1}])  # 0.1 is rounded to float32 on both sides
    assert out[0] == (S, FWD)
    out, _, _ = run("iflt(0.5, density)", 2, [{6: 0.5}, {6: 0.6}])
    assert [s for s, _ in out] == [F, S]


@pytest.mark.parametrize("r", [0.0, 0.25, 0.5, 0.75, 0.9999999])
def test_choose_matches_a_float32_cumulative_sum(r):
    import numpy as np

    probs = [0.1, 0.2, 0.3]
    cum = np.cumsum(np.array(probs, dtype=np.float32), dtype=np.float32)
    expected = next((i for i, c in enumerate(cum) if c > np.float32(r)), len(probs))
    assert choose(probs, r) == expected


# --------------------------------------------------------------------------
# Draw keys, nested draws, and run_trace (found by mutation testing)


def _untagged(tree):
    """The same tree with every probm's tag removed, as trees built in code have."""
    from kbt.nodes import Prob, with_children

    kids = tuple(_untagged(c) for c in tree.children)
    if isinstance(tree, Prob):
        return Prob(tree.probs, kids)
    return with_children(tree, kids) if kids else tree


NESTED = ("seqm4(probm2(0.5, probm2(0.5, successl(), failurel()), successl()), "
          "repeat(1, probm2(0.5, successl(), failurel())), successd(probm2(0.5, failurel(), successl())), "
          "failured(probm2(0.5, successl(), successl())))")


def test_untagged_probms_draw_from_their_preorder_positions():
    tree = parse_tree(NESTED)
    bare = _untagged(tree)
    from kbt.nodes import Prob, walk

    assert [n.tag for n in walk(tree) if isinstance(n, Prob)] == [0, 1, 2, 3, 4]
    assert [n.tag for n in walk(bare) if isinstance(n, Prob)] == [None] * 5
    for t in (tree, bare):
        used: list[int] = []
        Interpreter(t).tick([0.0] * N_ENTRIES, lambda key, used=used: used.append(key) or 0.25)
        assert used == [0, 1, 2, 3, 4], used  # probms under probm, repeat and both decorators draw too


def test_tags_decide_the_draw_keys_not_positions():
    from kbt.nodes import Prob, Seq

    tree = Seq((Prob((0.5,), (parse_tree("mf()"), parse_tree("ml()")), tag=7),
                Prob((0.5,), (parse_tree("mr()"), parse_tree("mf()")), tag=3)))
    used = []
    Interpreter(tree).tick([0.0] * N_ENTRIES, lambda key: used.append(key) or 0.75)
    assert used == [7, 3]


def test_an_unknown_node_is_a_type_error_naming_it():
    from dataclasses import dataclass

    from kbt.nodes import Node

    @dataclass(frozen=True)
    class Bogus(Node):
        pass

    with pytest.raises(TypeError, match="unknown node.*Bogus"):
        Interpreter(Bogus()).tick([0.0] * N_ENTRIES, lambda key: 0.0)


def test_run_trace_rounds_inputs_feeds_draws_per_tick_and_types_its_output():
    import numpy as np

    from kbt.interp import run_trace

    # 0.1 in double precision is below f32(0.1): only a rounded input ties.
    tree = parse_tree("selm2(seqm2(ifgecon(density, 0.1), mf()), probm2(0.5, ml(), mr()))")
    inputs = np.zeros((4, 7))
    inputs[:, 3] = [0.1, 0.1, 0.0, 0.0]
    seen = []
    statuses, boards = run_trace(tree, inputs, lambda t, key: seen.append((t, key)) or (0.2, 0.7)[t % 2])
    assert statuses.dtype == np.int8 and boards.dtype == np.float32 and boards.shape == (4, N_ENTRIES)
    assert list(boards[:, 0]) == [FWD, FWD, LEFT, RIGHT]  # 0.1 rounded ties; then the draws 0.2, 0.7
    assert seen == [(2, 0), (3, 0)]
    assert boards[0, 6] == np.float32(0.1)
