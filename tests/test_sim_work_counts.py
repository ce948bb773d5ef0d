"""The C core's work counters (benchmarks/sim_speed.py's sweep prints them): messages received and
contacts solved in the last run."""

import math
from pathlib import Path

import pytest

from kbt.io import read_tree
from kbt.sim import World, native

ROOT = Path(__file__).resolve().parent.parent
TREE = read_tree(ROOT / "trees" / "paper_fig5.bt")
SHORT = {"test_length": 20.0, "grid_cols": 3, "grid_rows": 3}


def counts(**kw):
    w = World(**{**SHORT, **kw})
    r = native.run(TREE, w, 4, 0)
    return r, native.last_receptions, native.last_contacts


def test_nobody_hears_when_reception_fails():
    assert counts(reception_prob=0.0)[1] == 0


def test_nobody_hears_out_of_range():
    # robots start 0.05 m apart on their grid and never overlap: a range below a diameter reaches nobody
    assert counts(message_range=0.03)[1] == 0


def test_everyone_hears_every_send_when_all_are_in_range():
    n = SHORT["grid_cols"] * SHORT["grid_rows"]
    diagonal = math.hypot(World().arena_width, World().arena_height)
    _, heard, _ = counts(reception_prob=1.0, message_range=diagonal * 1.01)
    assert heard > 0 and heard % (n - 1) == 0
    # the sends do not depend on the range: a wider one, still covering the arena, hears the same
    assert counts(reception_prob=1.0, message_range=diagonal * 3)[1] == heard


def test_receptions_follow_the_reception_probability():
    diagonal = math.hypot(World().arena_width, World().arena_height)
    every = counts(reception_prob=1.0, message_range=diagonal * 1.01)[1]
    some = counts(reception_prob=0.5, message_range=diagonal * 1.01)[1]
    assert 0.4 * every < some < 0.6 * every


@pytest.mark.parametrize("kw", [{}, {"reception_prob": 0.0}])
def test_counters_do_not_change_results(kw):
    # counting is bookkeeping: the same run twice gives the same result and counts
    assert counts(**kw) == counts(**kw)
