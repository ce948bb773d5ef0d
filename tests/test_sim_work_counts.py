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
def test_counters_start_afresh_each_run(kw):
    # a run's counts are its own, not carried over from an earlier run: the same run twice, the same counts
    assert counts(**kw) == counts(**kw)


def test_the_speed_benchmark_runs_and_prints_its_sweep(tmp_path):
    # a tiny invocation of benchmarks/sim_speed.py: the sweep's rows carry r_acc and the work counts
    import subprocess
    import sys

    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sim_speed.py"), "--runs", "1", "--repeat", "1",
                          "--robots", "4,9", "--sweep-length", "2", "--no-process"],
                         capture_output=True, text=True, check=True, cwd=tmp_path).stdout
    rows = {int(line.split()[0]): line.split() for line in out.splitlines()
            if line.strip() and line.split()[0].isdigit()}
    assert sorted(rows) == [4, 9]
    for cells in rows.values():
        r_kbt, r_pymunk, ratio, _vs_first, contacts, heard = map(float, cells[1:7])
        assert r_kbt > 0 and r_pymunk > 0 and abs(ratio - r_kbt / r_pymunk) < 0.01 * ratio + 0.005
        assert contacts >= 0 and heard > 0  # robots 0.05 m apart hear each other
    assert float(rows[4][4]) == 1.0
