"""Single-precision rounding and shortest text, in plain Python, against numpy's as the oracle.

kbt.nodes.f32 and kbt.format.format_number do not import numpy (so that fmt, size,
compile and show start fast); numpy's float32 cast and Dragon4 printing define what
they must give.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from kbt.format import format_number
from kbt.nodes import f32


def numpy_f32(x: float) -> float:
    with np.errstate(over="ignore"):
        return float(np.float32(x))


def numpy_text(x: float) -> str:
    v = np.float32(x)
    if v != 0 and not (1e-4 <= abs(v) < 1e7):
        return np.format_float_scientific(v, unique=True, trim="-", exp_digits=1).replace("e+", "e")
    return np.format_float_positional(v, unique=True, trim="0")


def float32s_from_bits(bits) -> list[float]:
    return [float(v) for v in np.asarray(bits, dtype=np.uint32).view(np.float32)]


def special_float32s() -> list[float]:
    """Powers of two (where the read-back interval is lopsided) with two neighbours each side,
    the printing switch points 1e-4 and 1e7, subnormals, the largest float32, zeros, inf, nan."""
    out = [0.0, -0.0, math.inf, -math.inf, math.nan]
    anchors = [np.float32(2.0) ** k for k in range(-149, 128)]
    anchors += [np.float32(1e-4), np.float32(1e7), np.float32(np.finfo(np.float32).max),
                np.float32(np.finfo(np.float32).tiny)]
    for a in anchors:
        i = int(np.array([a], dtype=np.float32).view(np.uint32)[0])
        out += float32s_from_bits([b for b in range(i - 2, i + 3) if 0 <= b < 0x7F800000])
    return out


def random_float32s(n: int, seed: int) -> list[float]:
    bits = np.random.default_rng(seed).integers(0, 2**32, size=n, dtype=np.uint64)
    return [v for v in float32s_from_bits(bits) if not math.isnan(v)]


def short_decimals(n: int, seed: int) -> list[float]:
    """What people write in trees: a few digits at every scale."""
    rng = np.random.default_rng(seed)
    return [float(f"{d}e{e}") for d, e in zip(rng.integers(1, 10**4, n), rng.integers(-12, 12, n))]


@pytest.mark.parametrize("values", ["special", "random", "decimals"])
def test_format_number_is_numpys_shortest_text(values):
    xs = {"special": special_float32s, "random": lambda: random_float32s(40_000, 1),
          "decimals": lambda: short_decimals(20_000, 2)}[values]()
    wrong = [(x, format_number(x), numpy_text(x)) for v in xs for x in (v, -v) if format_number(x) != numpy_text(x)]
    assert not wrong, wrong[:10]


def test_format_number_reads_back_as_the_same_float32():
    for v in random_float32s(20_000, 3) + special_float32s():
        if math.isfinite(v):
            assert f32(float(format_number(v))) == f32(v), v


@pytest.mark.parametrize("values", ["special", "random"])
def test_f32_rounds_as_numpys_float32(values):
    base = special_float32s() if values == "special" else random_float32s(20_000, 4)
    big = float(np.finfo(np.float32).max)
    half_ulp = 2.0 ** (127 - 24)  # beyond max + half an ulp, the cast overflows to inf
    xs = [big + half_ulp * k for k in (-1, -0.5, 0.5, 0.999, 1, 1.5)] + [1e39, 1e300, 5e-46, 7e-46, 1e-300]
    for v in base:
        xs += [v, v * (1 + 2**-25), v * (1 - 2**-25), v * 1.0000001]
    for x in xs + [-x for x in xs]:
        got, want = f32(x), numpy_f32(x)
        assert got == want or (math.isnan(got) and math.isnan(want)), (x, got, want)
        assert math.copysign(1, got) == math.copysign(1, want), x
