"""kbt's engine (physics = "kbt"): against the pymunk engine, determinism, records, conservation, imports."""

from __future__ import annotations

import dataclasses
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kbt.interp import Interpreter
from kbt.io import read_tree
from kbt.nodes import N_ENTRIES, Prob, walk
from kbt.parse import parse_tree
from kbt.randtree import random_tree
from kbt.sim import World, evaluate, simulate
from kbt.sim.parallel import simulate_many

FIG5 = read_tree("trees/paper_fig5.bt")
FORWARD = read_tree("trees/forward.bt")
KBT = World(physics="kbt", test_length=60.0)
ENGINES = [dataclasses.replace(KBT, physics=p) for p in ("kbt", "pymunk")]
QUIET = {"linear_noise": 0.0, "angular_noise": 0.0, "linear_bias": 0.0, "angular_bias": 0.0}


def tree(text: str):
    return parse_tree(text, "<test>")


def probm_tree():
    """A random tree with a probm that moves (so that draws matter)."""
    rng = random.Random(11)
    while True:
        t = random_tree(rng, max_depth=5, max_arity=4)
        if any(isinstance(n, Prob) for n in walk(t)) and any(type(n).__name__ == "Move" for n in walk(t)):
            return t


# --------------------------------------------------------------------------
# The same model as the pymunk engine


@pytest.mark.parametrize("cols", [1, 5])
def test_matches_the_pymunk_engine_where_contacts_come_one_at_a_time(cols):
    """Few robots touch one other at a time, so both engines compute the same run to rounding:
    the controller (sensing, messages, gradients, motion, the tree) is the same model."""
    w = {"grid_cols": cols, "grid_rows": 1, "test_length": 120.0}
    ours = simulate(FIG5, World(physics="kbt", **w), 3, [0, 1], record=True)
    ref = simulate(FIG5, World(physics="pymunk", batch=1, **w), 3, [0, 1], record=True)
    for a, b in zip(ours, ref):
        assert (a.food, a.pickups) == (b.food, b.pickups)
        ta, tb = a.trajectory, b.trajectory
        assert np.array_equal(ta.motor, tb.motor) and np.array_equal(ta.carrying, tb.carrying)
        assert np.array_equal(ta.time, tb.time)
        for f in ("x", "y", "heading"):
            assert np.max(np.abs(getattr(ta, f) - getattr(tb, f))) < 1e-6
        assert np.max(np.abs(ta.blackboard - tb.blackboard)) < 1e-5
    assert sum(r.pickups for r in ours) > 0


@pytest.mark.parametrize("mw, sw", [(9, 8), (17, 3), (16, 1), (2, 2)])
def test_matches_the_pymunk_engine_with_other_windows(mw, sw):
    """The region window (its counts a word of eight codes at a time, the last mw % 8 masked) and the
    smoothing window (summed two values a vector) at lengths other than the default's 7 and 5 (the
    median filter: the pymunk engine has no other)."""
    w = {"grid_cols": 5, "grid_rows": 1, "test_length": 60.0, "median_window": mw, "smoothing_window": sw}
    ours = simulate(FIG5, World(physics="kbt", **w), 3, [0], record=True)
    ref = simulate(FIG5, World(physics="pymunk", batch=1, **w), 3, [0], record=True)
    for a, b in zip(ours, ref):
        ta, tb = a.trajectory, b.trajectory
        assert (a.food, a.pickups) == (b.food, b.pickups)
        assert np.array_equal(ta.motor, tb.motor) and np.array_equal(ta.carrying, tb.carrying)
        assert np.max(np.abs(ta.blackboard - tb.blackboard)) < 1e-5


# --------------------------------------------------------------------------
# Determinism


def test_run_result_depends_only_on_tree_world_seed_and_index():
    alone = simulate(FIG5, KBT, 7, [3])[0]
    assert simulate(FIG5, KBT, 7, range(10))[3] == alone
    assert simulate(FIG5, KBT, 7, [12, 3, 3])[1:] == [alone, alone]
    assert simulate_many(FIG5, KBT, 7, range(6), workers=2)[3] == alone
    assert simulate(FIG5, dataclasses.replace(KBT, batch=3), 7, [3])[0] == alone  # batch is pymunk's only


def test_a_tree_draws_from_its_own_tags_whatever_equal_tree_ran_before():
    # Prob.tag takes no part in ==: two equal trees with other tags draw from other streams, and the
    # image the core gets (remembered per tree) must be each one's own, not the first equal tree's
    from kbt.sim import native

    base = probm_tree()
    probs = [n for n in walk(base) if isinstance(n, Prob)]
    swapped = {id(p): dataclasses.replace(p, tag=len(probs) + 7 - i) for i, p in enumerate(probs)}

    def retag(n):
        n = swapped.get(id(n), n)
        kids = getattr(n, "children", ())
        if hasattr(n, "child"):
            return dataclasses.replace(n, child=retag(n.child))
        return dataclasses.replace(n, children=tuple(retag(c) for c in kids)) if kids else n

    other = retag(base)
    assert other == base and [n.tag for n in walk(other) if isinstance(n, Prob)] != \
        [n.tag for n in walk(base) if isinstance(n, Prob)]
    native._tree_image_of.cache_clear()
    alone = list(native._tree_image(other)[1])
    native._tree_image_of.cache_clear()
    native._tree_image(base)
    assert list(native._tree_image(other)[1]) == alone != list(native._tree_image(base)[1])


def test_recorded_runs_are_bit_identical_and_recording_changes_nothing():
    a = simulate(FIG5, KBT, 2, [0, 1], record=True)
    b = simulate_many(FIG5, KBT, 2, [1, 0], workers=2, record=True)[::-1]
    plain = simulate(FIG5, KBT, 2, [0, 1])
    for x, y, p in zip(a, b, plain):
        assert (x.food, x.pickups, x.fitness) == (y.food, y.pickups, y.fitness) == (p.food, p.pickups, p.fitness)
        for f in dataclasses.fields(x.trajectory):
            assert np.array_equal(getattr(x.trajectory, f.name), getattr(y.trajectory, f.name)), f.name


def test_evaluate_honours_world_runs():
    w = dataclasses.replace(KBT, runs=4)
    assert evaluate(FIG5, w, 1) == pytest.approx(np.mean([r.fitness for r in simulate(FIG5, w, 1, range(4))]))
    assert len(simulate(FIG5, w, 1)) == 4


# --------------------------------------------------------------------------
# Records: blackboards and draws replay through the interpreter


@pytest.mark.parametrize("w", ENGINES, ids=lambda w: w.physics)
def test_recorded_blackboards_and_draws_replay_through_the_interpreter(w):
    t = probm_tree()
    (res,) = simulate(t, w, 5, [0], record=True)
    tr = res.trajectory
    n_keys = max(n.tag for n in walk(t) if isinstance(n, Prob)) + 1
    assert tr.blackboard.shape == tr.x.shape + (N_ENTRIES,) and tr.blackboard.dtype == np.float32
    assert tr.draws.shape == tr.x.shape + (n_keys,) and tr.draws.dtype == np.float32
    ticks = w.n_steps // w.tick_steps
    for r in range(w.n_robots):
        it = Interpreter(t)
        for k in range(ticks):
            bb = [float(v) for v in tr.blackboard[k, r]]
            it.tick(bb, lambda key, k=k, r=r: float(tr.draws[k, r, key]))
            assert bb[0] == tr.motor[k, r]
            if k + 1 < ticks:  # what the tree leaves in its own entries is what it sees next tick
                assert np.array_equal(np.float32(bb[:3]), tr.blackboard[k + 1, r, :3])


def test_draws_have_no_columns_without_probm():
    (res,) = simulate(FORWARD, KBT, 0, [0], record=True)
    assert res.trajectory.draws.shape == res.trajectory.x.shape + (0,)


# --------------------------------------------------------------------------
# Conservation, for both engines


@pytest.mark.parametrize("w", ENGINES, ids=lambda w: w.physics)
def test_still_robots_collect_nothing_and_stay_put(w):
    for text in ("successl()", "seqm2(ifgecon(carrying_food, 2.0), mf())"):
        res = simulate(tree(text), w, 0, range(3), record=True)
        assert all(r.food == 0 and r.pickups == 0 and r.fitness == 0 for r in res)
        t = res[0].trajectory
        assert np.all(t.motor == 0)
        assert np.ptp(t.x, axis=0).max() < 1e-9 and np.ptp(t.y, axis=0).max() < 1e-9


@pytest.mark.parametrize("w", ENGINES, ids=lambda w: w.physics)
def test_robots_stay_in_the_arena_and_apart(w):
    w = dataclasses.replace(w, test_length=300.0)
    hw, hh, r = w.arena_width / 2, w.arena_height / 2, w.robot_radius
    # Both engines let bodies overlap by the slop (0.5 mm) and correct deeper overlaps over a few
    # steps; a crowd pressing on one robot reaches about 4 mm in either (seed 3: 3.4 mm kbt, 3.8 mm pymunk).
    tol = 5e-3
    for res in simulate(FORWARD, w, 3, range(3), record=True):
        x, y = res.trajectory.x, res.trajectory.y
        assert np.max(np.abs(x)) < hw - r + tol and np.max(np.abs(y)) < hh - r + tol
        d = np.hypot(x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :])
        d[:, np.arange(w.n_robots), np.arange(w.n_robots)] = np.inf
        assert 2 * r - d.min() < tol
        assert np.ptp(x) > 0.5  # they did go somewhere


@pytest.mark.parametrize("physics", ["kbt", "pymunk"])
@pytest.mark.parametrize("distance, heard", [(0.11, True), (0.12, False)])
def test_messages_respect_range(physics, distance, heard):
    """Two still robots, one signalling: the other's received_signal (entry 3) and density (6)."""
    w = World(physics=physics, grid_cols=2, grid_rows=1, grid_spacing=distance, reception_prob=1.0,
              test_length=20.0, batch=1, **QUIET)
    (res,) = simulate(tree("seqm2(set(send_signal, 1.0), successl())"), w, 0, [0], record=True)
    bb = res.trajectory.blackboard
    if heard:
        assert np.all(bb[2:, :, 3] == 1.0)  # from the third tick on, both have heard the other
        # density (entry 6) is a moving average: once its window is full, one sender at `distance`
        later = bb[w.smoothing_window + 1:, :, 6]
        assert np.allclose(later, 1.0 / (np.pi * distance**2) / 1000.0, rtol=1e-6)
    else:
        assert np.all(bb[:, :, 3] == 0.0) and np.all(bb[:, :, 6] == 0.0)


# --------------------------------------------------------------------------
# World parameter, errors, imports


def test_physics_parameter_names_its_choices():
    from kbt.errors import UsageError

    with pytest.raises(UsageError, match="world parameter 'physics' must be one of \"kbt\", \"pymunk\""):
        World.from_dict({"physics": "box2d"})


def test_missing_compiler_is_a_one_line_error(tmp_path):
    probe = ("from kbt.sim import World, simulate; from kbt.io import read_tree; "
             "simulate(read_tree('trees/forward.bt'), World(physics='kbt', test_length=1.0), 0, [0])")
    env = {"PATH": "/usr/bin:/bin", "KBT_CACHE_DIR": str(tmp_path / "cache"), "CC": "/no/such/cc",
           "PYTHONPATH": ":".join(sys.path)}
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120, check=False)
    assert r.returncode != 0
    assert "install gcc" in r.stderr.strip().splitlines()[-1]


def test_kbt_engine_imports_neither_numba_nor_pymunk():
    probe = ("import sys; from kbt.sim import World, simulate; from kbt.io import read_tree; "
             "simulate(read_tree('trees/paper_fig5.bt'), World(physics='kbt', test_length=5.0), 0, [0]); "
             "print(sorted(m for m in ('numba', 'pymunk', 'dask', 'scipy') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


COPYING_CC = r"""#!/bin/sh
# A C compiler for kbt's simulator core that "builds" by copying the real core into
# its -o, slowly (half, a pause, the rest), once every build started has begun (or
# after 30 s), and notes any file under the cache's final name that is incomplete.
out=""
while [ $# -gt 0 ]; do
    [ "$1" = "-o" ] && out="$2"
    shift
done
echo "$out" > "$LOG/cc.$$"
i=0
while [ "$(ls "$LOG" | grep -c '^cc\.')" -lt 2 ] && [ $i -lt 300 ]; do
    i=$((i + 1))
    sleep 0.1
done
size=$(wc -c < "$REAL")
head -c $((size / 2)) "$REAL" > "$out"
sleep 0.3
for f in "$KBT_CACHE_DIR"/ksim-*.so; do
    [ -e "$f" ] && [ "$(wc -c < "$f")" -ne "$size" ] && echo "$f" >> "$LOG/partial"
done
cat "$REAL" > "$out"
"""


def test_two_processes_building_the_core_at_once_never_expose_a_partial_one(tmp_path):
    """Two kbt processes that find no simulator core both build it at once (as two test
    workers, or two `kbt sim`s, do on a fresh machine): each writes its own temporary file
    in the cache folder and moves it into place, so a partly written core is never under
    the cache's name, both run, and one core is left, no temporaries."""
    import os

    from kbt.sim import native

    real = Path(native._library_path())  # this process's core (built by now or here)
    cc = tmp_path / "cc"
    cc.write_text(COPYING_CC)
    cc.chmod(0o755)
    (log := tmp_path / "log").mkdir()
    cache = tmp_path / "cache"
    probe = ("from kbt.sim import World, simulate; from kbt.io import read_tree; "
             "print([r.fitness for r in simulate(read_tree('trees/paper_fig5.bt'), "
             "World(physics='kbt', test_length=5.0), 0, [0, 1])])")
    env = {**os.environ, "KBT_CACHE_DIR": str(cache), "CC": str(cc), "LOG": str(log), "REAL": str(real),
           "PYTHONPATH": os.pathsep.join(sys.path)}
    procs = [subprocess.Popen([sys.executable, "-c", probe], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=180) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in outs]
    want = [r.fitness for r in simulate(FIG5, World(physics="kbt", test_length=5.0), 0, [0, 1])]
    assert [out.strip() for out, _ in outs] == [str(want)] * 2
    temps = [Path((log / f).read_text().strip()) for f in os.listdir(log) if f.startswith("cc.")]
    assert len(temps) == 2 and temps[0] != temps[1], temps  # both built (at once, but for the 30 s bound)
    assert all(t.parent == cache for t in temps), temps  # beside the entry: the move is a rename
    assert not (log / "partial").exists(), (log / "partial").read_text()
    names = sorted(f.name for f in cache.iterdir())
    assert not [n for n in names if n.startswith(".")], names  # no temporary left
    (entry,) = [n for n in names if "ksim" in n]  # (beside the parser's tables)
    assert entry.startswith("ksim-") and (cache / entry).read_bytes() == real.read_bytes()


@pytest.mark.parametrize("sd", [0.02, 0.03, 0.06])
def test_a_heap_of_robots_has_every_overlapping_pair_as_a_contact(sd):
    """Sixty robots dropped on top of each other (more contacts than 4 n + 16, the room the core
    started with, for the denser heaps): at the first step, at rest where they were dropped, each
    pair closer than a diameter is a contact, none is lost (the oracle: the same test in numpy)."""
    from kbt.sim import native

    w = World(physics="kbt", arena_width=1.3, arena_height=0.9)
    rng = np.random.default_rng(5)
    xy = rng.normal(0.0, sd, (60, 2))
    arena = native.Arena(w, [tuple(p) for p in xy], np.zeros(len(xy)))
    arena.step(np.zeros((len(xy), 3)))
    dx = xy[None, :, 0] - xy[:, None, 0]
    dy = xy[None, :, 1] - xy[:, None, 1]
    r = w.robot_radius
    touching = int(np.triu(dx * dx + dy * dy < 4.0 * r * r, 1).sum())
    assert touching > 0
    assert arena.contacts == touching


def test_simulate_s_default_world_is_the_paper_s():
    assert simulate(FIG5, runs=[2]) == simulate(FIG5, World(), 0, [2]) != simulate(FIG5, KBT, 0, [2])
