"""kbt sim's statistics (kbt.sim.report, plain Python) are numpy's floats, bit for bit.

numpy is the oracle: np.mean/np.std (population)/np.min/np.max of a float64 array.  `kbt sim --json`
prints these floats in full, so "close" is not enough.  (Signed zeros are left out: which of 0.0 and
-0.0 numpy's min/max returns depends on its SIMD lanes; kbt's fitness, food and pickups are never -0.0.)
"""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest

from kbt.sim.report import STATS, describe, summary


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _numpy(values) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    with np.errstate(all="ignore"):
        q1, med, q3 = np.percentile(a, [25, 50, 75])
        return {"mean": float(a.mean()), "std": float(a.std()), "min": float(a.min()), "q1": float(q1),
                "median": float(med), "q3": float(q3), "max": float(a.max())}


def _values(rng: random.Random, n: int, kind: int) -> list[float]:
    if kind == 0:  # counts, as food and pickups
        return [rng.randint(0, 60) for _ in range(n)]
    if kind == 1:  # fitness-like
        return [rng.randint(0, 300) / 300 * rng.choice([1.0, 0.8, 0.192]) for _ in range(n)]
    if kind == 2:  # any magnitude and sign: rounding differs with the order of the additions
        return [rng.gauss(0, 1) * 10.0 ** rng.randint(-30, 30) for _ in range(n)]
    return [rng.choice([0.1, 1 / 3, 1e16, -1e16, 2.5, 7e-3, 1e-300]) for _ in range(n)]  # cancellation


def _check(values) -> None:
    got, want = describe(values), _numpy(values)
    assert list(got) == list(STATS)
    for s in STATS:
        assert _bits(got[s]) == _bits(want[s]) or (math.isnan(got[s]) and math.isnan(want[s])), (s, values)


def test_describe_is_numpys_for_random_runs():
    rng = random.Random(11)
    for trial in range(1500):
        # sizes around numpy's pairwise blocks (8 partial sums, blocks of 128) and over them
        n = rng.choice([rng.randint(1, 20), rng.randint(100, 140), rng.randint(1, 1100)])
        _check(_values(rng, n, trial % 4))


@pytest.mark.parametrize("n", [7, 8, 9, 15, 16, 17, 127, 128, 129, 255, 256, 257, 1000, 8191, 8192, 8193, 20000])
def test_describe_is_numpys_at_block_edges(n):
    rng = random.Random(n)
    for kind in (1, 2, 3):
        _check(_values(rng, n, kind))


@pytest.mark.parametrize("values", [
    [5.0], [0.0, 0.0], [math.nan, 1.0], [1.0, math.nan], [1.0, math.inf], [math.inf, -math.inf],
    [1e308, 1e308, -1e308], [2.0**53, 1.0, 1.0, -(2.0**53)] * 3,
], ids=repr)
def test_describe_is_numpys_at_the_edges(values):
    _check(values)


def test_summary_has_the_three_quantities_and_every_run():
    class R:  # a RunResult's fields that summary reads
        def __init__(self, run, food, pickups, fitness):
            self.run, self.food, self.pickups, self.fitness = run, food, pickups, fitness

    runs = [(0, 3, 5), (1, 0, 2), (2, 7, 9)]
    rs = [R(i, f, p, f / 300) for i, f, p in runs]
    s = summary(rs)
    assert s == {
        "fitness": describe([f / 300 for _, f, _ in runs]),
        "food": {**describe([3, 0, 7]), "total": 10},
        "pickups": describe([5, 2, 9]),
        "per_run": [{"run": i, "food": f, "pickups": p, "fitness": f / 300} for i, f, p in runs],
    }
    assert list(s) == ["fitness", "food", "pickups", "per_run"]  # the order --json prints
    assert s["pickups"]["max"] == 9.0 and s["food"]["max"] == 7.0  # (not the same numbers twice)
