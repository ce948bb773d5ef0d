"""What each part of the kilobox preset is worth: the preset with one group set back to the paper's default.

    python benchmarks/kilobox_ablation.py trees/paper_fig5.bt --runs 200

Same seed for every row, so the differences between rows are paired.  Prints
one JSON line per row: the group set back, mean fitness, sem.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from kbt.io import read_tree
from kbt.sim import World, simulate

GROUPS = {
    "none (the full preset)": [],
    "start_poses": ["start_poses"],
    "clocks": ["kilotick", "clock_rate_sd", "clock_offset"],
    "majority filter": ["region_filter"],
    "initial_density": ["initial_density"],
    "distance_resolution": ["distance_resolution"],
    "gradient_ties": ["gradient_ties"],
    "hops_without_messages": ["hops_without_messages"],
    "noise and biases": ["linear_noise", "angular_noise", "linear_bias", "angular_bias"],
    "speeds": ["forward_speed", "turn_speed", "turn_forward_speed"],
    "restitution": ["restitution"],
    "wall_radius": ["wall_radius"],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tree")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    tree = read_tree(args.tree)
    preset, paper = World.preset("kilobox").to_dict(), World().to_dict()
    for name, keys in GROUPS.items():
        world = World.from_dict({**preset, **{k: paper[k] for k in keys}})
        f = [r.fitness for r in simulate(tree, world, args.seed, range(args.runs))]
        print(json.dumps({"tree": args.tree, "back to default": name, "mean": round(statistics.fmean(f), 4),
                          "sem": round(statistics.stdev(f) / len(f) ** 0.5, 4)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
