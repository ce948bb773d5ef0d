"""Evolution's evaluation speed: evaluations per second on 1 and on 2 worker processes, one run.

    python benchmarks/evolve_speed.py [--trees 24] [--seed 0] [--world FILE.toml] [--repeat 2]

The workload is what one generation sends out: `--trees` random initial
trees (kbt evolve's generator), each evaluated by 10 simulations of the
paper's world (300 s, 25 robots).  The same tasks are timed in this process
(what `--workers 1` does) and on a pool of 2 spawned processes (`--workers
2`), both warmed up first (numba kernels loaded in every process), best of
--repeat.  Also checks that both give identical fitness values.  The machine
may be shared: read the ratio, and the load average printed with it.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kbt.evolve.convert import text_of
from kbt.evolve.evaluate import Evaluator, PoolEvaluator, Task
from kbt.evolve.operators import Variation, new_individual
from kbt.sim import World


def timed(evaluator: Evaluator, tasks: list[Task], repeat: int) -> tuple[float, list]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = evaluator.map(tasks)
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--world", default=None)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()

    load_before = os.getloadavg()[0]
    world = World.load(args.world) if args.world else World()
    world_json = json.dumps(world.to_dict(), sort_keys=True)
    random.seed(args.seed)
    texts = [text_of(new_individual(Variation())) for _ in range(args.trees)]
    tasks = [Task(t, 12345, 0, world.runs) for t in texts]
    warm = tasks[:2]

    serial = Evaluator(world_json)
    serial.map(warm)
    t1, r1 = timed(serial, tasks, args.repeat)
    with PoolEvaluator(world_json, 2) as pool:
        pool.map(warm)  # both processes load the kernels
        t2, r2 = timed(pool, tasks, args.repeat)
    robot_seconds = world.n_robots * world.test_length * world.runs * len(tasks)
    print(f"{len(tasks)} evaluations of {world.runs} simulations ({world.n_robots} robots, "
          f"{world.test_length:g} s); load average before: {load_before:.2f}")
    print(f"{'':14}{'seconds':>9}{'evals/s':>10}{'r_acc':>10}")
    for name, t in (("1 process", t1), ("2 workers", t2)):
        print(f"{name:14}{t:9.2f}{len(tasks) / t:10.2f}{robot_seconds / t:10.3g}")
    print(f"speed-up with 2 workers: {t1 / t2:.2f}x; identical results: {r1 == r2}")
    print(f"load average after: {os.getloadavg()[0]:.2f} (2 cores)")


if __name__ == "__main__":
    main()
