"""World validation under hostile values (issue 13: C2, C3, H3, W3, C1 in TOML, U5).

The class: every parameter, every way of being out of range, is a one-line
UsageError naming it; every world that is accepted can be simulated (bounded
steps, periods and memory, the nest, food region and start grid inside the
arena, a finite food_max).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kbt.errors import UsageError
from kbt.sim.world import (
    MAX_PERIOD_STEPS,
    MAX_STEPS,
    MAXIMA,
    MINIMA,
    World,
    check_memory,
    memory_estimate,
    memory_limit,
)

ROOT = Path(__file__).resolve().parent.parent
FIELDS = {f.name: f for f in dataclasses.fields(World)}
NUMERIC = [n for n, f in FIELDS.items() if f.type in ("int", int, "float", float)]
INTS = [n for n in NUMERIC if FIELDS[n].type in ("int", int)]


def test_every_numeric_parameter_has_an_upper_bound():
    assert set(NUMERIC) <= set(MAXIMA), sorted(set(NUMERIC) - set(MAXIMA))
    for name, most in MAXIMA.items():
        assert FIELDS[name].default <= most, name


def _hostile_values(name: str) -> list:
    most = MAXIMA[name]
    values = [most * 2 + 1, 10**400, -(10**400), 10**5000, float("nan"), float("inf"), float("-inf"), True,
              "1", None, [1]]
    if name in INTS:
        values += [0, -1, most + 1, 1.5, 2**63, 2**64 + 1]
    else:
        values += [most * (1 + 1e-9), 1e308, -1e-300]
        if FIELDS[name].metadata["check"] == "positive":
            values += [0.0, 0, -0.0]
        if name in MINIMA:
            values += [MINIMA[name] / 2, 5e-324]
    return values


@pytest.mark.parametrize("name", NUMERIC)
def test_out_of_range_values_are_one_line_errors_naming_the_parameter(name):
    for value in _hostile_values(name):
        with pytest.raises(UsageError) as err:
            World.from_dict({name: value}, "w.toml")
        msg = str(err.value)
        assert "\n" not in msg and f"'{name}'" in msg and msg.startswith("w.toml: "), (value, msg)
        assert len(msg) < 400, msg


@pytest.mark.parametrize("name", NUMERIC)
def test_each_bound_is_inclusive_where_the_relations_allow(name):
    # The largest value is accepted unless another parameter's relation forbids it (then the
    # message names a relation, not the range).
    try:
        World.from_dict({name: MAXIMA[name]})
    except UsageError as err:
        assert f"at most {MAXIMA[name]:g}, got" not in str(err)


def _accepted_world_is_simulable(w: World) -> None:
    assert 1 <= w.n_steps <= MAX_STEPS
    assert 1 <= w.tick_steps <= min(MAX_PERIOD_STEPS, w.n_steps)
    assert 1 <= w.message_steps <= min(MAX_PERIOD_STEPS, w.n_steps)
    assert w.sensing_rate <= w.physics_rate * (1 + 1e-12)
    assert math.isfinite(w.food_max) and w.food_max > 0
    assert w.nest_radius < min(w.arena_width, w.arena_height) / 2
    assert w.nest_radius <= w.food_radius < math.hypot(w.arena_width / 2, w.arena_height / 2)
    assert memory_estimate(w) <= memory_limit()
    assert w.hop_limit < 2**31 and w.solver_iterations < 2**31 and w.batch * w.n_robots < 2**31
    json.dumps(w.to_dict(), allow_nan=False)  # a world always travels as strict JSON


def _magnitudes(name: str):
    f = FIELDS[name]
    if name in INTS:
        return st.one_of(st.integers(-5, 5), st.integers(1, int(MAXIMA[name]) * 4), st.integers(2**31, 2**70))
    return st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                     st.floats(min_value=1e-12, max_value=MAXIMA[name] * 4),
                     st.floats(min_value=-1.0, max_value=1.0) if f.metadata["check"] != "positive" else st.just(1.0))


@st.composite
def _overrides(draw):
    names = draw(st.lists(st.sampled_from(NUMERIC), min_size=1, max_size=draw(st.sampled_from([1, 2, 4])),
                          unique=True))
    return {n: draw(_magnitudes(n)) for n in names}


@settings(max_examples=600, deadline=None)
@given(_overrides())
def test_any_override_is_either_a_simulable_world_or_a_usage_error(data):
    try:
        w = World.from_dict(data)
    except UsageError as err:
        assert "\n" not in str(err)
        return
    _accepted_world_is_simulable(w)


@pytest.mark.parametrize("data, word", [
    ({"nest_radius": 5, "food_radius": 6}, "nest_radius"),
    ({"arena_width": 0.3, "arena_height": 0.3}, "nest_radius"),
    ({"food_radius": 1.8}, "food_radius"),  # beyond every corner of the 3 x 2 arena
    ({"fitness_distance": 1e-320}, "fitness_distance"),
    ({"message_rate": 1e-9}, "message_rate"),
    ({"control_rate": 1e-9}, "control_rate"),
    ({"sensing_rate": 1e300}, "sensing_rate"),
    ({"sensing_rate": 20}, "sensing_rate' must be at most physics_rate"),
    ({"control_rate": 20}, "control_rate' must be at most physics_rate"),
    ({"message_rate": 20}, "message_rate' must be at most physics_rate"),
    ({"sensing_rate": 0.01, "test_length": 10}, "sensing_rate' must be at least 1 / test_length"),
    ({"physics_rate": 1000, "control_rate": 0.05, "test_length": 100}, "control_rate"),
    ({"test_length": 86400, "physics_rate": 1000}, "test_length"),
    ({"grid_cols": 60, "grid_rows": 60, "batch": 1000, "arena_width": 10, "arena_height": 10,
      "test_length": 3000, "physics": "pymunk"}, "one batch of 1000 runs needs about"),
    ({"grid_cols": 60, "grid_rows": 60, "arena_width": 10, "arena_height": 10, "test_length": 86400,
      "physics_rate": 100, "velocity_damping": 5}, "one run needs about"),
])
def test_worlds_the_model_cannot_mean_are_refused(data, word):
    with pytest.raises(UsageError, match=word):
        World.from_dict(data)


def test_memory_is_estimated_before_allocating_with_the_figure():
    w = World()
    check_memory(w, 200, workers=2, record=True)  # the README's examples fit
    for runs in (10**12, 10**9):
        with pytest.raises(UsageError, match=r"--runs \d+: the simulation needs about [\d.e+]+ GiB"):
            check_memory(w, runs)
    # The estimate grows with what is kept: records, runs, workers.
    assert memory_estimate(w, 100, record=True) > memory_estimate(w, 100) > memory_estimate(w)


def test_memory_estimate_bounds_the_real_allocation():
    # The pymunk engine's arrays for one batch are within the estimate (noise, records, filters).
    import numpy as np

    from kbt.parse import parse_tree
    from kbt.sim.engine import Batch

    w = World(test_length=50.0, batch=3, physics="pymunk")
    b = Batch(parse_tree("mf()"), w, 0, range(3), record=True)
    arrays = [v for v in vars(b).values() if isinstance(v, np.ndarray)]
    assert sum(a.nbytes for a in arrays) <= memory_estimate(w, record=True)


def test_toml_with_a_whole_number_over_4300_digits_is_one_line(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text("batch = " + "7" * 5000 + "\n")
    with pytest.raises(UsageError, match="w.toml: a number is out of range"):
        World.load(p)
    p.write_text("arena_width = " + "1" * 400 + "\n")
    with pytest.raises(UsageError, match="'arena_width' must be at most 1000"):
        World.load(p)


def test_a_byte_order_mark_starts_a_world_file(tmp_path):
    p = tmp_path / "w.toml"
    p.write_bytes("\ufefftest_length = 60\n".encode())
    assert World.load(p).test_length == 60


def _kbt(*args, cwd=None, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "kbt", *args], check=False, capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=timeout)


def test_hostile_world_files_are_refused_by_kbt_sim_at_once(tmp_path):
    tree = tmp_path / "t.bt"
    tree.write_text("mf()\n")
    cases = {"batch = 1000000000": "batch", "hop_limit = 100000000000000000000": "hop_limit",
             "median_window = 1000000000": "median_window", "physics_rate = 1e9": "physics_rate",
             "solver_iterations = 10000000000000": "solver_iterations", "test_length = 1e9": "test_length",
             "smoothing_window = 1000000000": "smoothing_window", "message_rate = 1e-9": "message_rate"}
    for i, (line, word) in enumerate(cases.items()):
        w = tmp_path / f"w{i}.toml"
        w.write_text(f"test_length = 20\n{line}\n" if "test_length" not in line else line + "\n")
        res = _kbt("sim", str(tree), "--runs", "1", "--world", str(w))
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
        assert word in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    res = _kbt("sim", str(tree), "--runs", "1000000000000")
    assert res.returncode == 2 and "GiB" in res.stderr and "Traceback" not in res.stderr


_LIMIT_PROBE = """
import resource, sys
from kbt.sim.world import address_space_limit
soft = int(sys.argv[1])
_, hard = resource.getrlimit(resource.RLIMIT_AS)
if soft >= 0:
    resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
got, (want, _) = address_space_limit(), resource.getrlimit(resource.RLIMIT_AS)
print(got, None if want == resource.RLIM_INFINITY else want)
"""


@pytest.mark.parametrize("soft", [-1, 1 << 33, 1 << 34, (1 << 40) + 4096, 2**63 - 4096])
def test_the_address_space_limit_is_getrlimit_s(soft):
    # read from /proc/self/limits where it is there: the oracle is resource.getrlimit, in a process of its own
    r = subprocess.run([sys.executable, "-c", _LIMIT_PROBE, str(soft)], capture_output=True, text=True, timeout=60,
                       check=True)
    got, want = r.stdout.split()
    assert got == want
    if soft >= 0:
        assert want == str(soft)


def test_the_address_space_limit_without_proc_is_getrlimit_s(monkeypatch):
    import builtins
    import resource

    from kbt.sim import world

    def no_proc(path, *args, **kwargs):
        raise FileNotFoundError(2, "No such file or directory", path)

    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    monkeypatch.setattr(builtins, "open", no_proc)
    assert world.address_space_limit() == (None if soft == resource.RLIM_INFINITY else soft)
