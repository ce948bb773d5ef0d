"""Simulator speed: r_acc for 10 simulations of 25 robots, against a physics-only baseline.

    python benchmarks/sim_speed.py [TREE] [--repeat 5] [--runs 10]

r_acc = robots x simulated seconds / wall seconds (the paper's measure; its
simulator reached about 8e4).  The baseline is the same pymunk space (same
bodies with the same mass, moment and friction, walls and start poses, each
body given its forward velocity once) stepped the same number of times with
nothing else: no controller, sensing, messages or per-step reads and writes.
Both are timed in the same process, interleaved --repeat times (best of
each), after a warm-up run that loads the numba kernels.

pymunk's step costs more the more contacts it solves, and robots that push
into each other with friction stay in contact far more than the baseline's
coasting bodies do, so a third figure splits the full run: the time inside
pymunk's step (timed by wrapping it, in a separate run) and the rest, with the
mean number of contacts per robot in each.
Targets (issue 3): r_acc >= 1.6e5 on one core, and full <= 2 x baseline.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kbt.io import read_tree
from kbt.sim import World
from kbt.sim.engine import Batch


def timed(f) -> tuple[float, float]:
    """(wall, cpu) seconds of f(): CPU time is the steadier measure on a shared machine."""
    w, c = time.perf_counter(), time.process_time()
    f()
    return time.perf_counter() - w, time.process_time() - c


def time_full(tree, world: World, runs: range) -> tuple[float, float]:
    sim = Batch(tree, world, 0, runs)
    return timed(sim.advance)


def contacts_per_robot(space, n_robots: int) -> float:
    """The mean number of robots and walls each robot touches now."""
    touching = [0]

    def count(arb) -> None:
        touching[0] += len(arb.contact_point_set.points) > 0

    for body in list(space.bodies)[:n_robots]:  # bodies in insertion order: the robots first
        body.each_arbiter(count)
    return touching[0] / n_robots


def split_full(tree, world: World, runs: range) -> tuple[float, float, float]:
    """(seconds inside pymunk's step, seconds in everything else, mean contacts per robot) of one full run."""
    sim = Batch(tree, world, 0, runs)
    step, spent, contacts = sim.space.step, [0.0], []

    def timed_step(dt: float) -> None:
        t = time.process_time()
        step(dt)
        spent[0] += time.process_time() - t

    sim.space.step = timed_step
    total = 0.0
    while sim.step_index < world.n_steps:
        t = time.process_time()
        sim.advance(100)
        total += time.process_time() - t
        contacts.append(contacts_per_robot(sim.space, sim.N))
    return spent[0], total - spent[0], sum(contacts) / len(contacts)


def baseline_contacts(tree, world: World, runs: range) -> float:
    sim = physics_only(tree, world, runs)
    contacts = []
    for _ in range(world.n_steps // 100):
        for _ in range(100):
            sim.space.step(world.dt)
        contacts.append(contacts_per_robot(sim.space, sim.N))
    return sum(contacts) / len(contacts)


def physics_only(tree, world: World, runs: range) -> Batch:
    sim = Batch(tree, world, 0, runs)
    headings = sim.fst[sim.K.F_ANGLE]
    for body, a in zip(sim.space.bodies, headings):  # bodies in insertion order: robot r is body r
        body.velocity = (world.forward_speed * math.cos(a), world.forward_speed * math.sin(a))
    return sim


def time_physics(tree, world: World, runs: range) -> tuple[float, float]:
    space, dt, steps = physics_only(tree, world, runs).space, world.dt, world.n_steps

    def run() -> None:
        for _ in range(steps):
            space.step(dt)

    return timed(run)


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
    # Interleaved, so that load from other processes hits both alike.
    fulls, physs = [], []
    for _ in range(args.repeat):
        fulls.append(time_full(tree, world, runs))
        physs.append(time_physics(tree, world, runs))
    robot_seconds = args.runs * world.n_robots * world.test_length
    print(f"tree: {args.tree}")
    print(f"{args.runs} simulations x {world.n_robots} robots x {world.test_length:g} s "
          f"({world.n_steps} physics steps), best of {args.repeat}, interleaved")
    for i, clock in enumerate(("wall", "cpu")):
        full, phys = min(f[i] for f in fulls), min(p[i] for p in physs)
        print(f"{clock:4}: full {full:.3f} s (r_acc {robot_seconds / full:.3g}), physics only {phys:.3f} s "
              f"(r_acc {robot_seconds / phys:.3g}), ratio {full / phys:.2f}")
    inside, rest, contacts = min((split_full(tree, world, runs) for _ in range(args.repeat)),
                                 key=lambda t: t[0] + t[1])
    phys = min(p[1] for p in physs)
    print(f"cpu : full run split: pymunk step {inside:.3f} s ({inside / phys:.2f} x baseline), everything else "
          f"{rest:.3f} s ({rest / phys:.2f} x baseline); contacts per robot {contacts:.2f} (full), "
          f"{baseline_contacts(tree, world, runs):.2f} (baseline)")
    print("targets: r_acc >= 1.6e5, ratio <= 2")


if __name__ == "__main__":
    main()
