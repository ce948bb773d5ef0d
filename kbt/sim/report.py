"""Summaries of many runs: what `kbt sim` prints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .engine import RunResult

STATS = ("mean", "std", "min", "q1", "median", "q3", "max")


def _percentile(ordered: list[float], q: float) -> float:
    """np.percentile(values, q) (its default, linear method) of sorted values, the same float.

    In plain Python: numpy's own percentile imports numpy.ma, a tenth of `kbt sim`'s start-up.
    """
    virtual = q / 100 * (len(ordered) - 1)
    i = min(int(virtual), len(ordered) - 1)
    t = virtual - i
    a, b = ordered[i], ordered[min(i + 1, len(ordered) - 1)]
    diff = b - a
    return b - diff * (1 - t) if t >= 0.5 else a + diff * t


def describe(values: Sequence[float]) -> dict[str, float]:
    """mean, standard deviation, min, quartiles, median, max."""
    a = np.asarray(values, dtype=np.float64)
    ordered = sorted(float(v) for v in a)
    q1, med, q3 = (_percentile(ordered, q) for q in (25, 50, 75))
    return {"mean": float(a.mean()), "std": float(a.std()), "min": float(a.min()), "q1": float(q1),
            "median": float(med), "q3": float(q3), "max": float(a.max())}


def summary(results: Sequence[RunResult]) -> dict[str, Any]:
    """Statistics of fitness, food collected and pickups, plus every run's numbers."""
    return {
        "fitness": describe([r.fitness for r in results]),
        "food": describe([r.food for r in results]) | {"total": int(sum(r.food for r in results))},
        "pickups": describe([r.pickups for r in results]),
        "per_run": [{"run": r.run, "food": r.food, "pickups": r.pickups, "fitness": r.fitness}
                    for r in results],
    }
