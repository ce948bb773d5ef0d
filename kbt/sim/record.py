"""`kbt sim --record`: every robot at every control step, as columns in a .npz file.

Format `kbt-record-1` (numpy's .npz: a zip of named arrays, no pickles):

    run, robot, tick          int32   one row per robot per control step (2 Hz),
                                      sorted by run, then tick, then robot
    time                      float64 s since the start of the run (robots tick at
                                      their own phases, so times differ by robot)
    x, y                      float64 m, relative to the arena centre (the nest)
    heading                   float64 rad, the body's angle as pymunk integrates it
                                      (motors and contacts; not wrapped)
    motor                     int8    the tree's command that tick: 0 off, 1 left,
                                      2 right, 3 forward
    carrying                  int8    1 if carrying food after that tick's update
    summary_run, summary_food, summary_pickups, summary_fitness
                              one entry per run
    format, tree, world, seed 0-d metadata: format name, the tree (canonical text),
                              the world as JSON, the seed

Read it with `np.load(path)` or into pandas with
`pd.DataFrame({k: d[k] for k in COLUMNS})`.
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence

import numpy as np

from .engine import RunResult
from .world import World

FORMAT = "kbt-record-1"
COLUMNS = ("run", "robot", "tick", "time", "x", "y", "heading", "motor", "carrying")


def record_bytes(results: Sequence[RunResult], world: World, seed: int, tree_text: str) -> bytes:
    """The .npz bytes for recorded `results`."""
    cols: dict[str, list[np.ndarray]] = {c: [] for c in COLUMNS}
    for res in results:
        t = res.trajectory
        if t is None:
            raise ValueError(f"run {res.run} was not recorded")
        ticks, robots = t.x.shape
        cols["run"].append(np.full(ticks * robots, res.run, dtype=np.int32))
        cols["robot"].append(np.tile(np.arange(robots, dtype=np.int32), ticks))
        cols["tick"].append(np.repeat(np.arange(ticks, dtype=np.int32), robots))
        for name in ("time", "x", "y", "heading"):
            cols[name].append(getattr(t, name).ravel().astype(np.float64))
        cols["motor"].append(t.motor.ravel().astype(np.int8))
        cols["carrying"].append(t.carrying.ravel().astype(np.int8))
    arrays = {c: np.concatenate(v) if v else np.zeros(0) for c, v in cols.items()}
    arrays["summary_run"] = np.array([r.run for r in results], dtype=np.int32)
    arrays["summary_food"] = np.array([r.food for r in results], dtype=np.int32)
    arrays["summary_pickups"] = np.array([r.pickups for r in results], dtype=np.int32)
    arrays["summary_fitness"] = np.array([r.fitness for r in results], dtype=np.float64)
    arrays["format"] = np.array(FORMAT)
    arrays["tree"] = np.array(tree_text)
    arrays["world"] = np.array(json.dumps(world.to_dict(), sort_keys=True))
    arrays["seed"] = np.array(seed, dtype=np.int64)
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)
    return out.getvalue()
