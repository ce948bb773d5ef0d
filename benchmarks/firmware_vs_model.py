"""The firmware controller against kbt sim's controller model, over many runs (README, kbt firmware).

    python benchmarks/firmware_vs_model.py [--runs 200] [--seed 0] [--physics kbt|pymunk]

For trees/forward.bt and trees/paper_fig5.bt: the same runs (same start
headings, phases, biases, noise and reception draws) simulated with the
model (`kbt sim`) and with every robot running the firmware's host build
(`kbt sim --controller firmware`).  Prints each controller's mean fitness and
its standard error, the difference in combined standard errors, how many
runs delivered exactly the same food, and the wall time of each (one
process; the ratio is against the model in the same invocation).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kbt.firmware.sim import simulate_firmware
from kbt.io import read_tree
from kbt.sim import World
from kbt.sim.engine import simulate

TREES = ("trees/forward.bt", "trees/paper_fig5.bt")


def compare(tree, world, seed, runs):
    t0 = time.perf_counter()
    model = simulate(tree, world, seed, range(runs))
    t1 = time.perf_counter()
    firmware = simulate_firmware(tree, world, seed, range(runs))
    t2 = time.perf_counter()
    fm = np.array([r.fitness for r in model])
    ff = np.array([r.fitness for r in firmware])
    sem_m = fm.std(ddof=1) / np.sqrt(runs)
    sem_f = ff.std(ddof=1) / np.sqrt(runs)
    combined = float(np.hypot(sem_m, sem_f))
    same = sum(a.food == b.food for a, b in zip(model, firmware))
    return {"model": (float(fm.mean()), float(sem_m), t1 - t0), "firmware": (float(ff.mean()), float(sem_f), t2 - t1),
            "z": float((ff.mean() - fm.mean()) / combined) if combined else 0.0, "same_food": same}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--physics", choices=("kbt", "pymunk"), default="kbt")
    args = ap.parse_args()
    world = World(physics=args.physics)
    simulate(read_tree(str(ROOT / TREES[0])), world, args.seed, range(1))  # compile the model's kernels first
    print(f"{args.runs} runs each, seed {args.seed}, physics {args.physics}")
    print(f"{'tree':20} {'model':>16} {'firmware':>16} {'diff/sem':>8} {'same food':>10} {'model s':>8}"
          f" {'firmware s':>10}")
    for path in TREES:
        c = compare(read_tree(str(ROOT / path)), world, args.seed, args.runs)
        (mm, ms, mt), (fm, fs, ft) = c["model"], c["firmware"]
        print(f"{path:20} {mm:.4f} ± {ms:.4f}  {fm:.4f} ± {fs:.4f} {c['z']:8.2f} {c['same_food']:>6}/{args.runs}"
              f" {mt:8.1f} {ft:10.1f}")


if __name__ == "__main__":
    main()
