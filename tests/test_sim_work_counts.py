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
                          "--robots", "4,9", "--sweep-length", "2", "--no-process", "--no-baseline"],
                         capture_output=True, text=True, check=True, cwd=tmp_path).stdout
    rows = {int(line.split()[0]): line.split() for line in out.splitlines()
            if line.strip() and line.split()[0].isdigit()}
    assert sorted(rows) == [4, 9]
    for cells in rows.values():
        r_kbt, r_pymunk, ratio, _vs_first, contacts, heard = map(float, cells[1:7])
        assert r_kbt > 0 and r_pymunk > 0 and abs(ratio - r_kbt / r_pymunk) < 0.01 * ratio + 0.005
        assert contacts >= 0 and heard > 0  # robots 0.05 m apart hear each other
    assert float(rows[4][4]) == 1.0


def test_the_speed_benchmark_times_a_git_revision_of_kbt_as_its_baseline(tmp_path):
    # --baseline REV: kbt at REV, extracted from git and run in a child, timed with the others; here REV is
    # HEAD (issue 9's own revision would take numba's compile), so its figure is of the same code
    import os
    import subprocess
    import sys

    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", "HEAD"], capture_output=True,
                         text=True, check=False).stdout.strip()
    if not sha:
        pytest.skip("not a git checkout")
    env = dict(os.environ, KBT_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sim_speed.py"), "--runs", "1", "--repeat", "1",
                          "--robots", "4", "--sweep-length", "2", "--no-process", "--baseline", "HEAD"],
                         capture_output=True, text=True, check=True, cwd=tmp_path, env=env).stdout
    # label -> r_acc (three significant digits)
    rows = {line.split(" s ")[0].rsplit(None, 1)[0].strip(): float(line.split(" r_acc ")[1].split()[0])
            for line in out.splitlines() if " r_acc " in line and "x pymunk" in line}
    assert set(rows) == {"kbt", "pymunk", f"kbt at {sha[:7]}"}
    ratio = float(out.split(f"kbt against kbt at {sha[:7]}: ")[1].split("x")[0])
    assert abs(ratio - rows["kbt"] / rows[f"kbt at {sha[:7]}"]) < 0.015 * ratio + 0.01
    assert 0.2 < ratio < 5  # the same code, one tiny sample each
    assert (tmp_path / "cache" / f"rev-{sha[:12]}" / "kbt" / "sim" / "csim" / "ksim.c").is_file()
