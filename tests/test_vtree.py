"""The vectorised tree (kbt.sim.vtree) against the reference interpreter.

The differential tests tick random trees for several robots at once, with
random sensor traces, random (and tying) probm draws and random phase
subsets, and require the interpreter's status, motors and blackboard for
every robot on every tick.  The scenarios pin the edge cases by name.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kbt.format import format_tree
from kbt.interp import Interpreter, choose
from kbt.io import read_tree
from kbt.nodes import (
    MOTOR_FORWARD,
    N_ENTRIES,
    Compare,
    Const,
    Decorator,
    Entry,
    Move,
    Node,
    Prob,
    Repeat,
    Sel,
    Seq,
    Set,
    Status,
    count_nodes,
    f32,
    walk,
)
from kbt.parse import parse_tree
from kbt.randtree import VALUE_POOL, random_inputs, random_leaf, random_tree
from kbt.sim.vtree import VectorTree, cumulative

S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING
OFF, LEFT, RIGHT, FWD = 0, 1, 2, 3
ROOT = Path(__file__).resolve().parent.parent


def draw_pool(tree: Node) -> np.ndarray:
    """Draw values that tie with the tree's cumulative probabilities, plus edges."""
    vals = [0.0, f32(0.5), f32(1.0 - 2**-24)]
    for n in walk(tree):
        if isinstance(n, Prob):
            vals.extend(cumulative(n.probs))
    return np.array(vals, dtype=np.float32)


def random_draws(rng: np.random.Generator, pool: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    out = rng.random(shape, dtype=np.float32)
    tie = rng.random(shape) < 0.3
    out[tie] = pool[rng.integers(0, len(pool), int(tie.sum()))]
    return out


def differential(tree: Node, rng: np.random.Generator, n_robots: int, ticks: int,
                 p_tick: float, p_reset: float = 0.0) -> int:
    """Tick `tree` in a VectorTree and in one Interpreter per robot; compare.

    Returns the number of robot-ticks compared.
    """
    vt = VectorTree(tree, n_robots)
    interps = [Interpreter(tree) for _ in range(n_robots)]
    pool_vals = np.array(VALUE_POOL, dtype=np.float32)
    bb = np.zeros((n_robots, N_ENTRIES), dtype=np.float32)
    bb[:, :3] = pool_vals[rng.integers(0, len(pool_vals), (n_robots, 3))]  # stale motors too
    ref = [[float(v) for v in row] for row in bb]
    pool = draw_pool(tree)
    width = max(vt.n_keys, 1)
    compared = 0
    for t in range(ticks):
        if rng.random() < p_reset:
            vt.reset()
            interps = [Interpreter(tree) for _ in range(n_robots)]
        inputs = random_inputs(rng, n_robots)
        bb[:, 3:] = inputs
        for i in range(n_robots):
            ref[i][3:] = [float(v) for v in inputs[i]]
        draws = random_draws(rng, pool, (n_robots, width))
        robots = np.flatnonzero(rng.random(n_robots) < p_tick)
        rng.shuffle(robots)
        if rng.random() < 0.5:
            robots = robots.astype(np.int32)
        statuses = vt.tick(bb, draws, robots)
        assert statuses.dtype == np.int8 and statuses.shape == robots.shape
        for q, i in enumerate(robots):
            want = interps[i].tick(ref[i], lambda key, i=i, draws=draws: float(draws[i, key]))
            assert statuses[q] == want, (format_tree(tree), t, i)
        expect = np.array(ref, dtype=np.float32)
        # Bitwise: -0.0 and 0.0 would differ in the C runtime's eyes too.
        assert np.array_equal(bb.view(np.int32), expect.view(np.int32)), (format_tree(tree), t)
        compared += len(robots)
    return compared


@pytest.mark.parametrize("chunk", range(20))
def test_random_trees_match_interpreter(chunk):
    # 20 x 100 = 2000 random trees, every node kind, arity up to 8, depth up to 8.
    rng = random.Random(1000 + chunk)
    nrng = np.random.default_rng(chunk)
    compared = 0
    for _ in range(100):
        tree = random_tree(rng, max_depth=rng.randint(1, 8), max_arity=rng.choice((2, 3, 4, 8)),
                           p_leaf=rng.choice((0.1, 0.3, 0.5)))
        compared += differential(tree, nrng, n_robots=rng.randint(1, 6), ticks=rng.randint(5, 25),
                                 p_tick=rng.choice((1.0, 0.6, 0.2)), p_reset=0.05)
    assert compared > 1000


def test_large_arity_and_probm_heavy_trees_match_interpreter():
    rng = random.Random(7)
    nrng = np.random.default_rng(7)
    for _ in range(40):
        n = rng.choice((2, 17, 63))
        kids = tuple(random_tree(rng, max_depth=3, max_arity=3) for _ in range(n))
        probs = tuple(f32(rng.choice((0.0, 0.01, 0.02, rng.random() / 10))) for _ in range(n - 1))
        for root in (Seq(kids), Sel(kids), Prob(probs, kids, tag=None)):
            differential(root, nrng, n_robots=4, ticks=12, p_tick=0.7)


def chain(rng: random.Random, levels: int) -> Node:
    """A tree `levels` deep: each level a one-child decorator/repeat/probm or a composite."""
    node = random_leaf(rng)
    for _ in range(levels - 1):
        r = rng.random()
        if r < 0.2:
            node = Repeat(rng.choice((1, 2, 3)), node)
        elif r < 0.4:
            node = Decorator(rng.choice((S, F)), node)
        else:
            other = random_leaf(rng)
            kids = (node, other) if rng.random() < 0.5 else (other, node)
            node = (Seq, Sel)[rng.random() < 0.5](kids) if r < 0.8 else Prob((f32(rng.random()),), kids)
    return node


def test_depth_200_trees_match_interpreter():
    rng = random.Random(3)
    nrng = np.random.default_rng(3)
    for _ in range(10):
        differential(chain(rng, 200), nrng, n_robots=3, ticks=30, p_tick=0.8)


def test_example_trees_match_interpreter():
    nrng = np.random.default_rng(11)
    for path in sorted((ROOT / "trees").glob("*.bt")):
        differential(read_tree(str(path)), nrng, n_robots=8, ticks=60, p_tick=0.3)


@pytest.mark.slow
def test_many_more_random_trees_match_interpreter():
    rng = random.Random(99)
    nrng = np.random.default_rng(99)
    done = 0
    while done < 10000:
        arity = rng.choice((2, 3, 5, 12))
        tree = random_tree(rng, max_depth=rng.randint(1, 4 if arity == 12 else 9), max_arity=arity,
                           p_leaf=rng.choice((0.1, 0.3)))
        if count_nodes(tree) > 3000:  # keep the interpreter's share bounded
            continue
        differential(tree, nrng, n_robots=rng.randint(1, 8), ticks=rng.randint(5, 40),
                     p_tick=rng.choice((1.0, 0.5, 0.2)), p_reset=0.02)
        done += 1


# --------------------------------------------------------------------------
# Scenarios


def run(vt: VectorTree, robots, bb=None, draws=None, inputs=None):
    """One tick of `robots`; returns (statuses, motors of those robots)."""
    bb = np.zeros((vt.n_robots, N_ENTRIES), np.float32) if bb is None else bb
    for k, v in (inputs or {}).items():
        bb[:, k] = f32(v)
    if draws is None:
        draws = np.zeros((vt.n_robots, max(vt.n_keys, 1)), np.float32)
    robots = np.asarray(robots, dtype=np.int64)
    st = vt.tick(bb, np.asarray(draws, np.float32), robots)
    return [Status(s) for s in st], [int(m) for m in bb[robots, 0]]


def test_second_move_in_a_tick_runs_on_the_next():
    vt = VectorTree(parse_tree("seqm3(mf(), ml(), mr())"), 2)
    bb = np.zeros((2, N_ENTRIES), np.float32)
    assert run(vt, [0, 1], bb) == ([R, R], [FWD, FWD])
    assert run(vt, [0], bb) == ([R], [LEFT])      # robot 0 resumes at ml, mr RUNNING
    assert run(vt, [0, 1], bb) == ([S, R], [RIGHT, LEFT])
    assert run(vt, [1], bb) == ([S], [RIGHT])


def test_motors_are_zeroed_only_for_ticked_robots():
    vt = VectorTree(parse_tree("ifgecon(detected_food, 0.5)"), 3)
    bb = np.full((3, N_ENTRIES), 7.0, np.float32)
    run(vt, [1], bb)
    assert bb[:, 0].tolist() == [7.0, 0.0, 7.0]
    assert (bb[:, 1:] == 7.0).all()


def test_probm_keeps_running_child_per_robot_without_new_draw():
    vt = VectorTree(parse_tree("probm2(0.5, seqm2(mf(), ml()), mr())"), 2)
    assert vt.n_keys == 1
    bb = np.zeros((2, N_ENTRIES), np.float32)
    # Robot 0 draws 0.1 -> child 0 (runs); robot 1 draws 0.9 -> mr.
    assert run(vt, [0, 1], bb, [[0.1], [0.9]]) == ([R, S], [FWD, RIGHT])
    # Robot 0 continues child 0 although its draw now says child 1.
    assert run(vt, [0, 1], bb, [[0.9], [0.1]]) == ([S, R], [LEFT, FWD])
    # Robot 0 chooses afresh; robot 1 continues.
    assert run(vt, [0, 1], bb, [[0.9], [0.9]]) == ([S, S], [RIGHT, LEFT])


def test_probm_tie_goes_to_the_next_child():
    # A cumulative sum must *exceed* r: r == 0.5 passes child 0 and child 1
    # (p = 0 adds nothing), so the last child takes it.
    vt = VectorTree(parse_tree("probm3(0.5, 0.0, mf(), ml(), mr())"), 3)
    below = np.nextafter(np.float32(0.5), np.float32(0))
    _, motors = run(vt, [0, 1, 2], draws=[[0.5], [below], [0.75]])
    assert motors == [RIGHT, FWD, RIGHT]
    assert [choose((0.5, 0.0), r) for r in (0.5, float(below), 0.75)] == [2, 0, 2]


def test_repeat_counts_per_robot_one_tick_per_success():
    vt = VectorTree(parse_tree("repeat(3, mf())"), 2)
    bb = np.zeros((2, N_ENTRIES), np.float32)
    assert run(vt, [0, 1], bb)[0] == [R, R]
    assert run(vt, [0], bb)[0] == [R]
    assert run(vt, [0], bb)[0] == [S]   # robot 0: third success
    assert run(vt, [1], bb)[0] == [R]   # robot 1: second
    assert run(vt, [0, 1], bb)[0] == [R, S]  # robot 0 restarts at 3


def test_reset_forgets_every_memory():
    vt = VectorTree(parse_tree("seqm2(repeat(2, mf()), probm2(0.5, seqm2(ml(), mr()), mf()))"), 1)
    bb = np.zeros((1, N_ENTRIES), np.float32)
    for _ in range(3):
        run(vt, [0], bb, [[0.1]])  # repeat done, probm child 0 running
    assert run(vt, [0], bb, [[0.9]]) == ([S], [RIGHT])
    run(vt, [0], bb, [[0.1]])
    vt.reset()
    assert run(vt, [0], bb, [[0.9]]) == ([R], [FWD])  # repeat from the start


def test_set_and_generic_comparisons():
    tree = parse_tree("seqm4(set(scratchpad, 0.25), iflt(0.25, received_signal), "
                      "ifge(-0.5, delta_density), set(send_signal, -1))")
    vt = VectorTree(tree, 2)
    bb = np.zeros((2, N_ENTRIES), np.float32)
    bb[:, 3] = [0.25, 1.0]   # tie fails the strict test for robot 0
    bb[:, 7] = [-0.5, -0.5]  # tie passes >=
    st, _ = run(vt, [0, 1], bb)
    assert st == [F, S]
    assert bb[:, 1].tolist() == [0.25, 0.25]
    assert bb[:, 2].tolist() == [0.0, -1.0]
    vt = VectorTree(Sel((Compare("lt", Const(2.0), Const(1.0)), Compare("ge", Const(1.0), Const(1.0)))), 1)
    assert run(vt, [0])[0] == [S]


def test_stream_keys_follow_tags_or_preorder():
    untagged = Seq((Prob((0.5,), (Move(1), Move(2))), Prob((0.5,), (Move(3), Move(1)))))
    assert VectorTree(untagged, 1).n_keys == 2
    # A simplified tree keeps its original tags: stream 3 is column 3.
    vt = VectorTree(Prob((0.5,), (Move(1), Move(2)), tag=3), 2)
    assert vt.n_keys == 4
    draws = np.zeros((2, 4), np.float32)
    draws[:, 3] = [0.9, 0.1]
    assert run(vt, [0, 1], draws=draws)[1] == [RIGHT, LEFT]
    assert VectorTree(Move(MOTOR_FORWARD), 1).n_keys == 0


def test_bad_arguments_are_rejected():
    vt = VectorTree(parse_tree("probm2(0.5, mf(), set(scratchpad, 1))"), 2)
    bb = np.zeros((2, N_ENTRIES), np.float32)
    draws = np.zeros((2, 1), np.float32)
    with pytest.raises(IndexError):
        vt.tick(bb, draws, np.array([2]))
    with pytest.raises(IndexError):
        vt.tick(bb, draws, np.array([-1]))
    with pytest.raises(TypeError):
        vt.tick(bb.astype(np.float64), draws, np.array([0]))
    with pytest.raises(TypeError):
        vt.tick(np.zeros((2, 20), np.float32)[:, ::2], draws, np.array([0]))
    with pytest.raises(ValueError):
        vt.tick(bb, np.zeros((2, 0), np.float32), np.array([0]))
    with pytest.raises(ValueError):
        vt.tick(np.zeros((1, N_ENTRIES), np.float32), draws, np.array([0]))
    # Convertible arguments are converted.
    st = vt.tick(bb, draws.astype(np.float64), [1, 0])
    assert st.tolist() == [S, S]
    assert vt.tick(bb, draws, np.array([], dtype=np.int64)).shape == (0,)
    with pytest.raises(ValueError):
        VectorTree(Compare("lt", Entry(12), Const(0.0)), 1)
    with pytest.raises(ValueError):
        VectorTree(Set(10, 0.0), 1)


def test_kernel_works_without_a_writable_cache(tmp_path):
    # No usable numba cache location: compile in memory, without warnings.
    blocker = tmp_path / "file"
    blocker.write_text("")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(blocker / "cache"),
               NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator")
    code = (
        "import numpy as np\n"
        "from kbt.parse import parse_tree\n"
        "from kbt.sim.vtree import VectorTree\n"
        "vt = VectorTree(parse_tree('seqm2(mf(), ml())'), 2)\n"
        "bb = np.zeros((2, 10), np.float32)\n"
        "print(vt.tick(bb, np.zeros((2, 1), np.float32), np.arange(2)).tolist(), bb[:, 0].tolist())\n"
    )
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[2, 2] [3.0, 3.0]"
    assert out.stderr == ""
