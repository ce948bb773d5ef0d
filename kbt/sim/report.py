"""Summaries of many runs: what `kbt sim` prints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .engine import RunResult

STATS = ("mean", "std", "min", "q1", "median", "q3", "max")


def describe(values: Sequence[float]) -> dict[str, float]:
    """mean, standard deviation, min, quartiles, median, max."""
    a = np.asarray(values, dtype=np.float64)
    q1, med, q3 = np.percentile(a, [25, 50, 75])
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
