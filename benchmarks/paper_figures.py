"""The paper's two reference figures (REFERENCE section 8), over 200 simulations each.

    python benchmarks/paper_figures.py [--runs 200] [--seed 0] [--workers 2]

Paper: trees/forward.bt about 0.03 (only moving forward), trees/paper_fig5.bt
0.075 (the fittest evolved tree).  Prints mean, spread and quartiles of the
fitness and the food collected per simulation.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kbt.io import read_tree
from kbt.sim import World
from kbt.sim.parallel import simulate_many
from kbt.sim.report import describe

FIGURES = (("trees/forward.bt", 0.03), ("trees/paper_fig5.bt", 0.075))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    world = World()
    print(f"{args.runs} simulations each, seed {args.seed}")
    print(f"{'tree':22} {'paper':>6} {'mean':>7} {'std':>7} {'sem':>7} {'q1':>7} {'median':>7} {'q3':>7}"
          f" {'food/run':>8}")
    for path, paper in FIGURES:
        t = time.perf_counter()
        res = simulate_many(read_tree(str(ROOT / path)), world, args.seed, range(args.runs), workers=args.workers)
        f = describe([r.fitness for r in res])
        food = describe([r.food for r in res])
        sem = f["std"] / len(res) ** 0.5
        print(f"{path:22} {paper:6.3f} {f['mean']:7.4f} {f['std']:7.4f} {sem:7.4f} {f['q1']:7.4f} "
              f"{f['median']:7.4f} {f['q3']:7.4f} {food['mean']:8.1f}   ({time.perf_counter() - t:.1f} s)")


if __name__ == "__main__":
    main()
