"""`kbt sim --coverage` overhead: the same runs simulated plain, and recorded + replayed for coverage.

    python benchmarks/coverage_overhead.py [--tree trees/paper_fig5.bt] [--runs 10] [--seed 0]

Both halves run in this invocation, one after the other, best of --repeat;
read the ratio (the machine may be shared).  Plain `kbt sim` runs the first
half only: coverage is off unless asked, so it costs nothing then.  Needs a
simulator that records blackboards and draws (Trajectory.blackboard).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kbt.coverage import Coverage
from kbt.io import read_tree
from kbt.sim import World, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", default=str(Path(__file__).resolve().parents[1] / "trees" / "paper_fig5.bt"))
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    tree, world, runs = read_tree(args.tree), World(), range(args.runs)
    simulate(tree, world, args.seed, [0])  # warm up (compiled kernels)
    plain, covered = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        simulate(tree, world, args.seed, runs)
        plain.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        cov = Coverage.empty(tree)
        for res in simulate(tree, world, args.seed, runs, record=True):
            cov.add_run(res)
        covered.append(time.perf_counter() - t0)
    p, c = min(plain), min(covered)
    print(f"{args.runs} runs of {args.tree}: plain {p:.2f} s, with coverage {c:.2f} s, ratio {c / p:.1f}x "
          f"({cov.robot_ticks:,} robot ticks replayed); load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
