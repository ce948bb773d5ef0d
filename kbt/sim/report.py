"""Summaries of many runs: what `kbt sim` prints."""

from __future__ import annotations

import math
from collections.abc import Sequence

TYPE_CHECKING = False  # (not typing's: importing typing is 4 ms of a plain `kbt sim`'s start-up)
if TYPE_CHECKING:
    from typing import Any

    from .engine import RunResult

STATS = ("mean", "std", "min", "q1", "median", "q3", "max")

# In plain Python, the same floats as numpy's (kbt sim's start-up need not import numpy for seven numbers):
# numpy sums float64 arrays pairwise, in blocks of at most 128 values, each summed in 8 interleaved partial sums.
_BLOCK = 128
_LANES = 8


def _pairwise_sum(values: Sequence[float], start: int, n: int) -> float:
    """values[start:start+n] summed in the order np.add.reduce sums a contiguous float64 array."""
    if n < _LANES:
        total = 0.0
        for v in values[start:start + n]:
            total += v
        return total
    if n <= _BLOCK:
        lanes = list(values[start:start + _LANES])
        whole = n - n % _LANES
        for base in range(start + _LANES, start + whole, _LANES):
            for j in range(_LANES):
                lanes[j] += values[base + j]
        total = ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3])) + ((lanes[4] + lanes[5]) + (lanes[6] + lanes[7]))
        for v in values[start + whole:start + n]:
            total += v
        return total
    half = n // 2
    half -= half % _LANES
    return _pairwise_sum(values, start, half) + _pairwise_sum(values, start + half, n - half)


def _sum(values: Sequence[float]) -> float:
    """float(np.sum(values)): the reduction starts from add's identity, 0.0."""
    return 0.0 + _pairwise_sum(values, 0, len(values))


def _mean(values: Sequence[float]) -> float:
    """float(np.mean(values))."""
    return _sum(values) / len(values)


def _std(values: Sequence[float], mean: float) -> float:
    """float(np.std(values)): the population standard deviation, as numpy computes it."""
    squares = [(v - mean) * (v - mean) for v in values]
    return math.sqrt(_sum(squares) / len(values))


def _extreme(values: Sequence[float], pick) -> float:
    """np.min/np.max: a nan anywhere is the answer."""
    if any(math.isnan(v) for v in values):
        return math.nan
    return pick(values)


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
    """mean, standard deviation (population), min, quartiles, median, max: numpy's floats, bit for bit."""
    a = [float(v) for v in values]
    ordered = sorted(a)
    q1, med, q3 = (_percentile(ordered, q) for q in (25, 50, 75))
    mean = _mean(a)
    return {"mean": mean, "std": _std(a, mean), "min": _extreme(a, min), "q1": q1,
            "median": med, "q3": q3, "max": _extreme(a, max)}


def summary(results: Sequence[RunResult]) -> dict[str, Any]:
    """Statistics of fitness, food collected and pickups, plus every run's numbers."""
    return {
        "fitness": describe([r.fitness for r in results]),
        "food": describe([r.food for r in results]) | {"total": int(sum(r.food for r in results))},
        "pickups": describe([r.pickups for r in results]),
        "per_run": [{"run": r.run, "food": r.food, "pickups": r.pickups, "fitness": r.fitness}
                    for r in results],
    }
