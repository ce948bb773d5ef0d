"""The world configuration: paper defaults, TOML overrides, errors that name the parameter."""

from __future__ import annotations

import dataclasses
import json

import pytest

from kbt.errors import KbtError
from kbt.sim import World


def test_defaults_are_the_papers_values():
    w = World()
    assert (w.arena_width, w.arena_height, w.nest_radius, w.food_radius) == (3.0, 2.0, 0.2, 0.3)
    assert (w.n_robots, w.grid_spacing, w.robot_radius) == (25, 0.05, 0.016)
    assert (w.test_length, w.physics_rate, w.control_rate, w.sensing_rate, w.median_window) == (300, 10, 2, 8, 7)
    assert (w.forward_speed, w.turn_speed) == (8e-3, 0.55)
    assert (w.linear_noise, w.angular_noise, w.linear_bias, w.angular_bias) == (1e-3, 0.2, 1.3e-3, 0.06)
    assert (w.message_range, w.reception_prob, w.hop_limit, w.smoothing_window) == (0.116, 0.95, 7, 5)
    assert w.food_max == pytest.approx(300.0)
    assert (w.n_steps, w.tick_steps, w.message_steps) == (3000, 5, 5)


def test_defaults_where_the_paper_is_silent_are_the_authors_simulators():
    # kilobox (the authors' Box2D simulator): one wheel stopped halves the speed, turning
    # centre 5 mm behind, damping 5 /s, robot friction 0.8, walls Box2D's 0.2 (mixed: 0.4).
    w = World()
    assert w.turn_forward_speed == pytest.approx(w.forward_speed / 2)
    assert (w.turn_centre_offset, w.velocity_damping) == (0.005, 5.0)
    assert w.robot_friction == 0.8 and w.wall_friction == pytest.approx((0.8 * 0.2) ** 0.5)


def test_dict_round_trip_is_json_safe():
    w = World(nest_radius=0.25, hop_limit=5, batch=3)
    d = json.loads(json.dumps(w.to_dict()))
    assert World.from_dict(d) == w
    assert World.from_dict({}) == World()


def test_ints_given_for_floats_become_floats():
    w = World(arena_width=4)
    assert isinstance(w.arena_width, float) and World.from_dict(w.to_dict()) == w


def test_load_overrides_flat_and_grouped(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text("test_length = 60\n[messages]\nreception_prob = 1.0\nhop_limit = 3\n")
    w = World.load(p)
    assert (w.test_length, w.reception_prob, w.hop_limit) == (60.0, 1.0, 3)
    assert dataclasses.replace(w, test_length=300.0, reception_prob=0.95, hop_limit=7) == World()


@pytest.mark.parametrize("text, message", [
    ("nest_radiuss = 0.2\n", "unknown world parameter 'nest_radiuss' (did you mean 'nest_radius'?)"),
    ("[motion]\nwarp = 9\n", "unknown world parameter 'warp'"),
    ("nest_radius = -0.2\n", "world parameter 'nest_radius' must be positive, got -0.2"),
    ("nest_radius = 'big'\n", "world parameter 'nest_radius' must be a number, got 'big'"),
    ("hop_limit = 2.5\n", "world parameter 'hop_limit' must be an integer, got 2.5"),
    ("hop_limit = true\n", "world parameter 'hop_limit' must be an integer, got True"),
    ("reception_prob = 1.5\n", "world parameter 'reception_prob' must be in [0, 1], got 1.5"),
    ("linear_noise = nan\n", "world parameter 'linear_noise' must be finite"),
    ("control_rate = 3\n", "world parameter 'control_rate' must divide 'physics_rate'"),
    ("food_radius = 0.1\n", "world parameter 'food_radius' must be at least nest_radius"),
    ("grid_spacing = 0.02\n", "world parameter 'grid_spacing' must be at least the robot diameter"),
    ("nest_radius = 0.2\n[x]\nnest_radius = 0.3\n", "world parameter 'nest_radius' given twice"),
    ("velocity_damping = 11\n", "world parameter 'velocity_damping' must be at most physics_rate (10)"),
    ("robot_friction = 0\n", "world parameter 'wall_friction' needs robot_friction > 0"),
    ("robot_friction = -1\n", "world parameter 'robot_friction' must not be negative"),
    ("nest_radius = \n", "not valid TOML"),
])
def test_load_errors_name_file_and_parameter(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(KbtError) as err:
        World.load(p)
    assert str(err.value).startswith(f"{p}: ")
    assert message in str(err.value)


def test_load_missing_file(tmp_path):
    with pytest.raises(KbtError, match="no such file"):
        World.load(tmp_path / "none.toml")


def test_every_parameter_is_documented():
    for name, default, unit, doc in World.describe():
        assert doc and getattr(World(), name) == default


def test_describe_quartiles_are_numpys():
    """describe's quartiles and median (plain Python) are np.percentile's, bit for bit."""
    import random

    import numpy as np

    from kbt.sim.report import describe

    rng = random.Random(7)
    for trial in range(3000):
        n = rng.randint(1, 40)
        if trial % 2:
            values = [rng.randint(0, 40) for _ in range(n)]
        else:
            values = [rng.random() * 10 ** rng.randint(-3, 3) for _ in range(n)]
        d = describe(values)
        q1, med, q3 = np.percentile(np.asarray(values, dtype=np.float64), [25, 50, 75])
        assert (d["q1"], d["median"], d["q3"]) == (float(q1), float(med), float(q3)), values
