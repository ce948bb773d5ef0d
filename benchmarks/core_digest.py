"""SHA-256 over whole runs of the C core, to show a speed-up changes no bit of any result.

    python benchmarks/core_digest.py

Four trees in five worlds (the paper's 25 robots, 400 and 1024 robots, the kilobox preset,
100 robots with restitution, quantised distances and first-heard ties), each run recorded
(trajectories, blackboards, draws) and not, hashed with its fitness, pickups and contact
count.  Run it before and after a change to kbt/sim/csim: the TOTAL line must not move.
On 2026-12-18 (sources of 7a43e42 to e4e83b1) it was
fe837ad50acd3a530c839cfc8d9bcad4fed587fd825e114c371858be70d87c08.
"""
import hashlib
import math
from pathlib import Path

import numpy as np

from kbt.io import read_tree
from kbt.sim import World, native
from kbt.sim.presets import PRESETS

ROOT = Path(__file__).resolve().parents[1]

TREES = ["trees/paper_fig5.bt", "trees/forward.bt", "trees/evolved/paper25_lineage03.bt",
         "trees/evolved/paper25_lineage10.bt"]

def gw(n, length, **kw):
    side = math.isqrt(n)
    return World(physics="kbt", grid_cols=side, grid_rows=side, test_length=length, **kw)

CASES = [("25x300x4", World(physics="kbt"), 4), ("400x30", gw(400, 30.0), 1), ("1024x10", gw(1024, 10.0), 1),
         ("kilobox25x100x2", World(physics="kbt", **PRESETS["kilobox"].overrides, test_length=100.0), 2),
         ("100x60rest", gw(100, 60.0, restitution=0.2, distance_resolution=0.001, gradient_ties="first"), 1)]

def feed(h, res):
    h.update(repr((res.run, res.food, res.pickups, res.fitness.hex() if isinstance(res.fitness, float) else res.fitness,
                   native.last_contacts)).encode())
    t = res.trajectory
    if t is not None:
        for f in ("time", "x", "y", "heading", "motor", "carrying", "blackboard", "draws"):
            a = getattr(t, f)
            h.update(f.encode()); h.update(np.ascontiguousarray(a).tobytes())

total = hashlib.sha256()
for path in TREES:
    tree = read_tree(str(ROOT / path))
    for name, w, runs in CASES:
        h = hashlib.sha256()
        for i in range(runs):
            rec = not (w.kilotick > 0)
            feed(h, native.run(tree, w, 7, i, record=rec))
            if rec:
                feed(h, native.run(tree, w, 7, i, record=False))
        d = h.hexdigest()
        total.update(d.encode())
        print(f"{path:40} {name:18} {d[:24]}", flush=True)
print("TOTAL", total.hexdigest())
