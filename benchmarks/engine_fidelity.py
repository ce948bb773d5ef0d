"""Fidelity of kbt's engine (physics = "kbt") against pymunk, the reference: fitness, food and pickups.

    python benchmarks/engine_fidelity.py [--runs 200] [--seed 0] [--workers 2] [--random 4]
                                         [--plot engine_fidelity.png] [--json out.json]

Each tree is simulated `--runs` times under both engines with the same seed,
so both start every run alike (start headings, phases, biases, motion noise
and event draws all come from the run's generator) and differ only in their
physics.  Trees: every trees/*.bt (forward.bt and paper_fig5.bt among them)
and `--random` random trees from kbt.randtree that move and collect food
(screened with 10 runs of a different seed).  A tree passes when the two
mean fitnesses are within 3 combined standard errors,
|m_kbt - m_pymunk| <= 3 sqrt(sem_kbt^2 + sem_pymunk^2).  The plot shows the
distributions of food and pickups per run under both engines, tree by tree.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import random
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np

from kbt.format import format_tree
from kbt.io import read_tree
from kbt.randtree import random_tree
from kbt.sim import World, simulate
from kbt.sim.parallel import simulate_many


def moving_foragers(count: int, world: World, known: list, seed: int = 1) -> list:
    """Random trees that move and collect some food (10 runs, seed 99, kbt's engine), each behaving
    unlike the `known` trees and the others picked (not the same food and pickups in every run)."""
    rng = random.Random(seed)
    seen = {tuple((r.food, r.pickups) for r in simulate(t, world, 99, range(10))) for t in known}
    out = []
    while len(out) < count:
        tree = random_tree(rng, max_depth=5, max_arity=4)
        res = simulate(tree, world, 99, range(10))
        sig = tuple((r.food, r.pickups) for r in res)
        if np.mean([r.pickups for r in res]) >= 2 and sig not in seen:
            seen.add(sig)
            out.append(tree)
    return out


def stats(xs) -> tuple[float, float]:
    xs = np.asarray(xs, dtype=float)
    return float(xs.mean()), float(xs.std(ddof=1) / math.sqrt(len(xs)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--random", type=int, default=4, help="random moving trees to add to trees/*.bt")
    ap.add_argument("--only-random", action="store_true", help="skip trees/*.bt")
    ap.add_argument("--plot", default="engine_fidelity.png")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    ours, ref = World(physics="kbt"), World(physics="pymunk")
    files = [(p.name, read_tree(str(p))) for p in sorted((ROOT / "trees").glob("*.bt"))]
    randoms = [(f"random{i}", t) for i, t in enumerate(moving_foragers(args.random, ours, [t for _, t in files]))]
    trees = (files if not args.only_random else []) + randoms
    rows = []
    print(f"{args.runs} runs per tree and engine, seed {args.seed}; fitness mean +- sem; "
          "z = |difference| / combined sem (pass: z <= 3)")
    print(f"{'tree':26} {'pymunk':>17} {'kbt':>17} {'z':>5}  {'food p/k':>11} {'pickups p/k':>13}")
    for name, tree in trees:
        t0 = time.perf_counter()
        a = simulate_many(tree, ref, args.seed, range(args.runs), workers=args.workers)
        t1 = time.perf_counter()
        b = simulate_many(tree, ours, args.seed, range(args.runs), workers=args.workers)
        t2 = time.perf_counter()
        (ma, sa), (mb, sb) = stats([r.fitness for r in a]), stats([r.fitness for r in b])
        comb = math.hypot(sa, sb)
        z = abs(ma - mb) / comb if comb > 0 else (0.0 if ma == mb else math.inf)
        row = {"tree": name, "text": format_tree(tree), "pymunk": [ma, sa], "kbt": [mb, sb], "z": z,
               "pass": z <= 3, "food": [[r.food for r in a], [r.food for r in b]],
               "pickups": [[r.pickups for r in a], [r.pickups for r in b]],
               "seconds": [t1 - t0, t2 - t1]}
        rows.append(row)
        fa, fb = np.mean(row["food"][0]), np.mean(row["food"][1])
        pa, pb = np.mean(row["pickups"][0]), np.mean(row["pickups"][1])
        print(f"{name:26} {ma:8.4f} +- {sa:.4f} {mb:8.4f} +- {sb:.4f} {z:5.2f}  {fa:5.1f}/{fb:5.1f} "
              f"{pa:6.1f}/{pb:6.1f}  {'ok' if z <= 3 else 'FAIL'}  ({t1 - t0:.1f} s / {t2 - t1:.1f} s)",
              flush=True)
    n_pass = sum(r["pass"] for r in rows)
    print(f"{n_pass} of {len(rows)} trees within 3 combined sem")
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": args.runs, "seed": args.seed, "rows": rows,
                                               "world": dataclasses.asdict(ours)}, indent=1))
    plot(rows, args.plot)
    print(f"plot: {args.plot}")


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(max(8, 1.1 * len(rows)), 7), sharex=True)
    for ax, key in zip(axes, ("food", "pickups")):
        data, pos = [], []
        for i, r in enumerate(rows):
            data += [r[key][0], r[key][1]]
            pos += [3 * i, 3 * i + 1]
        parts = ax.violinplot(data, positions=pos, showmedians=True, widths=0.9)
        for j, body in enumerate(parts["bodies"]):
            body.set_facecolor("tab:blue" if j % 2 == 0 else "tab:orange")
            body.set_alpha(0.6)
        ax.set_ylabel(f"{key} per run")
        ax.grid(axis="y", alpha=0.3)
    axes[1].set_xticks([3 * i + 0.5 for i in range(len(rows))])
    axes[1].set_xticklabels([r["tree"].removesuffix(".bt") for r in rows], rotation=30, ha="right")
    axes[0].set_title("pymunk (blue) vs kbt's engine (orange): food and pickups per run, "
                      f"{len(rows[0]['food'][0])} runs each")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


if __name__ == "__main__":
    main()
