"""Simulator speed: r_acc for 10 simulations of 25 robots, against a physics-only baseline.

    python benchmarks/sim_speed.py [TREE] [--repeat 5] [--runs 10]

r_acc = robots x simulated seconds / wall seconds (the paper's measure; its
simulator reached about 8e4).  The baseline is the same pymunk space (same
bodies, walls and start poses, each body given its forward velocity once)
stepped the same number of times with nothing else: no controller, sensing,
messages or per-step reads and writes.  Both are timed in the same process,
best of --repeat, after a warm-up run that loads the numba kernels.
Targets (issue 3): r_acc >= 1.6e5 on one core, and full <= 2 x baseline.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kbt.io import read_tree  # noqa: E402
from kbt.sim import World  # noqa: E402
from kbt.sim.engine import Batch  # noqa: E402


def time_full(tree, world: World, runs: range) -> float:
    sim = Batch(tree, world, 0, runs)
    t = time.perf_counter()
    sim.advance()
    return time.perf_counter() - t


def time_physics(tree, world: World, runs: range) -> float:
    sim = Batch(tree, world, 0, runs)
    for body in sim.space.bodies:
        body.velocity = (world.forward_speed * math.cos(body.angle), world.forward_speed * math.sin(body.angle))
    space, dt = sim.space, world.dt
    t = time.perf_counter()
    for _ in range(world.n_steps):
        space.step(dt)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tree", nargs="?", default=str(Path(__file__).resolve().parents[1] / "trees/paper_fig5.bt"))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args()
    tree = read_tree(args.tree)
    world = World(batch=args.runs)
    runs = range(args.runs)
    time_full(tree, world, runs)  # warm-up: numba cache load
    full = min(time_full(tree, world, runs) for _ in range(args.repeat))
    phys = min(time_physics(tree, world, runs) for _ in range(args.repeat))
    robot_seconds = args.runs * world.n_robots * world.test_length
    print(f"tree: {args.tree}")
    print(f"{args.runs} simulations x {world.n_robots} robots x {world.test_length:g} s "
          f"({world.n_steps} physics steps), best of {args.repeat}")
    print(f"full simulation:   {full:.3f} s   r_acc = {robot_seconds / full:.3g}")
    print(f"physics only:      {phys:.3f} s   r_acc = {robot_seconds / phys:.3g}")
    print(f"ratio full/physics: {full / phys:.2f}   (targets: r_acc >= 1.6e5, ratio <= 2)")


if __name__ == "__main__":
    main()
