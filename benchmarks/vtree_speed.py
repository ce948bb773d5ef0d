"""Microseconds per VectorTree.tick call, in the simulator's setting.

250 robots (10 arenas x 25), ticked in 5 phase groups of 50: each physics
step ticks one group, as the simulator does.  Sensor inputs change every
step (that update is timed on its own and subtracted).  Baselines measured
in the same run: the reference interpreter looping over the same 50 robots,
and one trivial numpy operation (a fancy-index write of the group's motors),
which prices a single numpy call on this machine.

    python benchmarks/vtree_speed.py [--steps 3000] [--repeats 3] [--tree trees/paper_fig5.bt]
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from kbt.interp import Interpreter
from kbt.io import read_tree
from kbt.nodes import N_ENTRIES, count_nodes
from kbt.randtree import random_inputs, random_tree
from kbt.sim.vtree import VectorTree

N_ROBOTS, PHASES = 250, 5


def trace(steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    inputs = random_inputs(rng, steps * N_ROBOTS).reshape(steps, N_ROBOTS, 7)
    draws = rng.random((steps, N_ROBOTS, 8), dtype=np.float32)
    groups = [np.arange(p, N_ROBOTS, PHASES, dtype=np.int64) for p in range(PHASES)]
    return inputs, draws, groups


def per_call(loop, steps: int, repeats: int) -> float:
    """Microseconds per step of loop(steps), best of `repeats` (the machine is shared)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        loop(steps)
        best = min(best, time.perf_counter() - t0)
    return best / steps * 1e6


def bench_vtree(tree, steps: int, repeats: int) -> tuple[float, float]:
    """(tick call, the input update every step costs on its own)."""
    inputs, draws, groups = trace(steps)
    vt = VectorTree(tree, N_ROBOTS)
    bb = np.zeros((N_ROBOTS, N_ENTRIES), np.float32)
    width = max(vt.n_keys, 1)
    d = [np.ascontiguousarray(draws[t, :, :width]) for t in range(steps)]
    vt.tick(bb, d[0], groups[0])  # compiled or loaded before timing

    def ticks(n):
        for t in range(n):
            bb[:, 3:] = inputs[t]
            vt.tick(bb, d[t], groups[t % PHASES])

    def inputs_only(n):
        for t in range(n):
            bb[:, 3:] = inputs[t]

    feed = per_call(inputs_only, steps, repeats)
    return per_call(ticks, steps, repeats) - feed, feed


def bench_interp(tree, steps: int, repeats: int) -> float:
    inputs, draws, groups = trace(steps)
    interps = [Interpreter(tree) for _ in range(N_ROBOTS)]
    boards = [[0.0] * N_ENTRIES for _ in range(N_ROBOTS)]

    def ticks(n):
        for t in range(n):
            for i in groups[t % PHASES]:
                b = boards[i]
                b[3:] = inputs[t, i].tolist()
                interps[i].tick(b, lambda key, i=i, t=t: float(draws[t, i, key]))

    return per_call(ticks, steps, repeats)


def bench_numpy(steps: int, repeats: int) -> float:
    _, _, groups = trace(1)
    bb = np.zeros((N_ROBOTS, N_ENTRIES), np.float32)

    def ops(n):
        for t in range(n):
            bb[groups[t % PHASES], 0] = 0.0

    return per_call(ops, steps, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="physics steps (tick calls) per measurement")
    ap.add_argument("--tree", default=str(ROOT / "trees" / "paper_fig5.bt"))
    ap.add_argument("--repeats", type=int, default=3, help="take the best of this many runs")
    args = ap.parse_args()

    fig5 = read_tree(args.tree)
    rnd = random_tree(random.Random(12), max_depth=6, max_arity=4)
    rows = []
    for name, tree in ((Path(args.tree).name, fig5), ("random tree (seed 12)", rnd)):
        label = f"{name}, {count_nodes(tree)} nodes"
        us, feed = bench_vtree(tree, args.steps, args.repeats)
        rows.append((f"VectorTree.tick  [{label}]", us))
        rows.append((f"Interpreter x50  [{label}]", bench_interp(tree, min(args.steps, 300), args.repeats)))
    rows.append(("numpy: bb[group, 0] = 0 (one numpy call)", bench_numpy(args.steps, args.repeats)))
    rows.append(("numpy: bb[:, 3:] = inputs (input update, subtracted)", feed))

    base = rows[0][1]
    print(f"{N_ROBOTS} robots, phase groups of {N_ROBOTS // PHASES}, {args.steps} steps, best of {args.repeats}")
    print(f"{'microseconds per call':60s} {'us':>8s} {'/ vtree':>8s}")
    for name, us in rows:
        print(f"{name:60s} {us:8.2f} {us / base:8.2f}")
    print(f"\ntree cost of one 300 s batch ({args.steps} calls, {Path(args.tree).name}): "
          f"{base * args.steps / 1e3:.1f} ms")


if __name__ == "__main__":
    main()
