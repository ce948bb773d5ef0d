"""World presets (`World.preset`, `World.resolve`, `--world NAME`) and the kilobox parameters."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest

from kbt.errors import UsageError
from kbt.io import read_tree
from kbt.sim import World, simulate
from kbt.sim.engine import Batch
from kbt.sim.presets import KILOBOX_PARAMETERS, NOT_SIMULATED, PRESETS, not_simulated

ROOT = Path(__file__).resolve().parent.parent


def _toml(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ----------------------------------------------------------------------
# Loading


def test_kilobox_preset_values():
    w = World.preset("kilobox")
    # evo_forage.world: 25 robots on kbt's own 5 x 5 grid, headings from the file (degrees there).
    assert len(w.start_poses) == w.n_robots == 25
    assert [p[:2] for p in w.start_poses] == pytest.approx(Batch.start_positions(w))
    assert w.start_poses[0][2] == pytest.approx(math.radians(-131.628872))
    assert w.start_poses[24][2] == pytest.approx(math.radians(-102.024217))
    assert w.start_poses[12] == pytest.approx((0.0, 0.0, math.radians(94.420830)))
    # Motors: 70 units of 0.000113 m/s; 15 mm between the wheels.
    assert w.forward_speed == pytest.approx(0.00791)
    assert w.turn_speed == pytest.approx(0.00791 / 0.015)
    assert w.turn_forward_speed == pytest.approx(0.003955)
    assert (w.linear_noise, w.angular_noise, w.linear_bias, w.angular_bias) == (0.0005, 0.3, 0.00125, 0.06)
    assert w.tick_steps == 6 and w.n_steps == 3000  # 500 ticks in 300 s
    assert (w.kilotick, w.control_kiloticks, w.sensing_kiloticks) == (0.032768, 17, 5)
    assert (w.clock_rate_sd, w.clock_offset) == (0.025, 0.2)
    assert (w.region_filter, w.median_window, w.gradient_ties, w.hops_without_messages) == (
        "majority", 8, "first", "keep")
    # What kilobox shares with the paper's world stays.
    d = World()
    for key in ("arena_width", "arena_height", "nest_radius", "food_radius", "robot_radius", "message_range",
                "reception_prob", "hop_limit", "far_distance", "smoothing_window", "velocity_damping",
                "robot_friction", "wall_friction", "collision_slop", "test_length", "physics_rate"):
        assert getattr(w, key) == getattr(d, key), key


def test_default_world_keeps_todays_model():
    w = World()
    assert not_simulated(w) == []
    assert w.start_poses == () and w.kilotick == 0.0 and w.region_filter == "median"
    assert w.gradient_ties == "shortest" and w.hops_without_messages == "limit"
    assert w.initial_density == 0.0 and w.distance_resolution == 0.0
    assert w.restitution == 0.0 and w.wall_radius == 0.0


def test_every_new_parameter_is_documented_and_listed():
    names = {f.name for f in fields(World)}
    assert set(KILOBOX_PARAMETERS) <= names
    assert all(set(v) <= set(KILOBOX_PARAMETERS) for v in NOT_SIMULATED.values())
    for name, _default, _unit, doc in World.describe():
        assert doc, name
    for preset in PRESETS.values():
        assert set(preset.overrides) <= names


def test_preset_round_trips_through_json():
    w = World.preset("kilobox")
    back = World.from_dict(json.loads(json.dumps(w.to_dict())))
    assert back == w and hash(back) == hash(w)
    assert World.preset("kilobox") == w  # the same every time


def test_unknown_preset_names_it():
    with pytest.raises(UsageError, match="unknown world preset 'kilobx'.*did you mean 'kilobox'"):
        World.preset("kilobx")


# ----------------------------------------------------------------------
# Overrides


def test_toml_starts_from_its_preset(tmp_path):
    p = _toml(tmp_path, "over.toml",
              'preset = "kilobox"\ntest_length = 60\n[messages]\nreception_prob = 1.0\n')
    w = World.load(p)
    k = World.preset("kilobox")
    assert w.test_length == 60 and w.reception_prob == 1.0
    assert w.start_poses == k.start_poses and w.forward_speed == k.forward_speed
    # The same as layering on the command line.
    q = _toml(tmp_path, "plain.toml", "test_length = 60\nreception_prob = 1.0\n")
    assert World.resolve(["kilobox", str(q)]) == w


def test_later_specs_override_earlier_ones(tmp_path):
    a = _toml(tmp_path, "a.toml", "forward_speed = 0.01\ntest_length = 30\n")
    w = World.resolve([str(a), "kilobox"])
    assert w.forward_speed == World.preset("kilobox").forward_speed  # the preset came later
    assert w.test_length == 30  # the preset does not set it
    w2 = World.resolve(["kilobox", str(a)])
    assert w2.forward_speed == 0.01 and w2.start_poses == World.preset("kilobox").start_poses
    assert World.resolve([]) == World()


def test_override_back_to_default(tmp_path):
    p = _toml(tmp_path, "o.toml", 'preset = "kilobox"\nstart_poses = []\nregion_filter = "median"\n')
    w = World.load(p)
    assert w.start_poses == () and w.region_filter == "median"
    assert "start_poses" not in not_simulated(w) and "region_filter" not in not_simulated(w)


@pytest.mark.parametrize("text, match", [
    ('preset = "kilobx"\n', r"key 'preset': unknown world preset 'kilobx'"),
    ("preset = 3\n", r"unknown world preset 3"),
    ('region_filter = "mean"\n', r"'region_filter' must be one of 'median', 'majority', got 'mean'"),
    ('gradient_ties = 1\n', r"'gradient_ties' must be one of"),
    ("start_poses = [[0, 0]]\n", r"'start_poses': pose 0 must be \[x, y, heading\]"),
    ('start_poses = "grid"\n', r"'start_poses' must be a list"),
    ("start_poses = [[0, 0, 0]]\n", r"one pose per robot \(grid_cols x grid_rows = 25\), got 1"),
    ("grid_cols = 2\ngrid_rows = 1\nstart_poses = [[0, 0, 0], [0.02, 0, 1]]\n", r"poses 0 and 1 overlap"),
    ("grid_cols = 2\ngrid_rows = 1\nstart_poses = [[0, 0, 0], [1.49, 0, 1]]\n", r"pose 1 .* through a wall"),
    ("kilotick = 0.001\ncontrol_kiloticks = 5\n", r"'control_kiloticks'.*at least one physics step"),
    ("kilotick = 0.03\nclock_rate_sd = 0.5\n", r"'clock_rate_sd' must be at most 0.2"),
    ("restitution = 1.5\n", r"'restitution' must be"),
    ("wall_radius = 0.9\n", r"'wall_radius': the start grid does not fit"),
    ("initial_density = -1\n", r"'initial_density' must not be negative"),
])
def test_bad_values_name_the_parameter(tmp_path, text, match):
    p = _toml(tmp_path, "bad.toml", text)
    with pytest.raises(UsageError, match=match) as err:
        World.load(p)
    assert str(p) in str(err.value)


def test_missing_spec_hints_at_presets():
    with pytest.raises(UsageError, match=r"kilobx: no such file, nor a world preset "
                                         r"\(did you mean the preset 'kilobox'\?\)"):
        World.resolve(["kilobx"])


def test_errors_name_the_spec_that_caused_them(tmp_path):
    bad = _toml(tmp_path, "bad.toml", "grid_cols = 4\n")  # 20 robots but the preset gives 25 poses
    with pytest.raises(UsageError, match=r"bad.toml: .*one pose per robot"):
        World.resolve(["kilobox", str(bad)])


# ----------------------------------------------------------------------
# Simulating (kbt's engine models all of kilobox's parameters but restitution; see NOT_SIMULATED)


def test_kilobox_world_simulates_deterministically():
    tree = read_tree(str(ROOT / "trees/paper_fig5.bt"))
    w = World.from_dict({**World.preset("kilobox").to_dict(), "test_length": 20.0, "batch": 2})
    a = simulate(tree, w, 5, range(3))
    b = simulate(tree, w, 5, [2, 0, 1])
    assert [(r.run, r.food, r.pickups) for r in a] == sorted((r.run, r.food, r.pickups) for r in b)


def _kbt(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "kbt", *args], cwd=cwd, capture_output=True, text=True, check=False)


def test_cli_world_preset_and_override(tmp_path):
    over = _toml(tmp_path, "over.toml", "test_length = 5\n")
    res = _kbt("sim", "trees/forward.bt", "--runs", "1", "--world", "kilobox", "--world", str(over), "--json")
    assert res.returncode == 0, res.stderr
    assert "does not model" not in res.stderr  # kbt's engine simulates the whole preset
    assert json.loads(res.stdout)["runs"] == 1
    ref = _toml(tmp_path, "ref.toml", 'physics = "pymunk"\ntest_length = 5\nbatch = 1\n')
    res = _kbt("sim", "trees/forward.bt", "--runs", "1", "--world", "kilobox", "--world", str(ref))
    assert res.returncode == 0, res.stderr
    assert 'physics = "pymunk" does not model start_poses, kilotick' in res.stderr  # says what it ignores
    res = _kbt("sim", "trees/forward.bt", "--world", "kilobx")
    assert res.returncode == 2 and "did you mean the preset 'kilobox'" in res.stderr
    assert "Traceback" not in res.stderr
    helptext = _kbt("sim", "--help").stdout
    assert "kilobox" in helptext and "--world" in helptext


# ----------------------------------------------------------------------
# benchmarks/kilobox.py's translation (no kilobox needed)


def _bench():
    spec = importlib.util.spec_from_file_location("kilobox_bench", ROOT / "benchmarks/kilobox.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fig5_translates_to_kilobox_world_file_tree():
    kb = _bench()
    # worlds/evo_forage.world's tree (bh_tree), whitespace removed.
    want = ("selm3(seqm2(ifgtvar(1,3),mf()),seqm3(seqm3(ml(),ifgtvar(7,2),mf()),ifgtvar(7,2),"
            "seqm2(seqm3(seqm3(ml(),ifgtvar(8,8),mf()),ifgtvar(7,1),mf()),mf())),"
            "seqm3(ml(),repeat(5,ifltcon(8,-0.05853)),ml()))")
    assert kb.to_kilobox(read_tree(str(ROOT / "trees/paper_fig5.bt"))) == want
    # Every kbt entry maps to a distinct Btdisperse index.
    assert sorted(kb.KILOBOX_INDEX.values()) == list(range(10))
    from kbt.parse import parse_tree

    assert kb.to_kilobox(parse_tree("seqm2(set(send_signal, 1e-3), ifgecon(carrying_food, 0.5))")) == (
        "seqm2(set(1,0.001),ifgtcon(9,0.5))")
    with pytest.raises(kb.Untranslatable):
        kb.to_kilobox(parse_tree("seqm5(mf(), mf(), mf(), mf(), mf())"))


def test_evolve_takes_a_preset(tmp_path):
    over = _toml(tmp_path, "short.toml", "test_length = 3\n")
    out = tmp_path / "run"
    res = _kbt("evolve", "-o", str(out), "--world", "kilobox", "--world", str(over), "--generations", "1",
               "--population", "5", "--sims", "1", "--final-runs", "0", "-q")
    assert res.returncode == 0, res.stderr
    world = json.loads((out / "checkpoint.json").read_text())["config"]["world"]
    assert World.from_dict(world) == World.from_dict(
        {**World.preset("kilobox").to_dict(), "test_length": 3.0, "runs": 1})


# ----------------------------------------------------------------------
# The kilobox parameters in kbt's engine


def _world(**over) -> World:
    return World.from_dict({**World().to_dict(), **over})


def test_fixed_start_poses_are_where_robots_start():
    from kbt.parse import parse_tree

    poses = [[(i % 5 - 2) * 0.06, (i // 5 - 2) * 0.06, 0.1 * i - 1.2] for i in range(25)]
    w = _world(start_poses=poses, test_length=2.0)
    res = simulate(parse_tree("successl()"), w, 3, [0, 1], record=True)  # nobody moves
    for r in res:
        tr = r.trajectory
        assert tr.x[0] == pytest.approx([p[0] for p in poses], abs=1e-12)
        assert tr.y[0] == pytest.approx([p[1] for p in poses], abs=1e-12)
        assert tr.heading[0] == pytest.approx([p[2] for p in poses], abs=1e-12)
    # Without them, headings are random and differ between runs.
    free = simulate(parse_tree("successl()"), _world(test_length=2.0), 3, [0, 1], record=True)
    assert list(free[0].trajectory.heading[0]) != list(free[1].trajectory.heading[0])


def test_wall_radius_is_a_smaller_arena():
    # Walls of radius r touch discs where bare walls r further in would; regions are centred.
    tree = read_tree(str(ROOT / "trees/forward.bt"))
    a = simulate(tree, _world(wall_radius=0.05, test_length=120.0), 1, range(4))
    b = simulate(tree, _world(arena_width=2.9, arena_height=1.9, test_length=120.0), 1, range(4))
    assert [(r.food, r.pickups) for r in a] == [(r.food, r.pickups) for r in b]
    c = simulate(tree, _world(test_length=120.0), 1, range(4))
    assert [(r.food, r.pickups) for r in a] != [(r.food, r.pickups) for r in c]


_KT = {"kilotick": 0.032768}


@pytest.mark.parametrize("base, over", [
    ({}, {"start_poses": [list(p) for p in World.preset("kilobox").start_poses]}),
    ({}, _KT),
    (_KT, {"clock_rate_sd": 0.025}),
    (_KT, {"clock_offset": 0.2}),
    ({"median_window": 8}, {"region_filter": "majority"}),
    ({}, {"initial_density": 1000.0}),
    ({}, {"distance_resolution": 0.01}),  # (0.001, kilobox's, changes none of these twelve)
    ({}, {"gradient_ties": "first"}),
    ({}, {"hops_without_messages": "keep"}),
    ({}, {"wall_radius": 0.02}),
    ({}, {"restitution": 0.5}),
])
def test_each_kilobox_parameter_reaches_the_engine(base, over):
    # Each one alone changes some of twelve runs of the Fig 5 tree (which reads the gradients),
    # and a world with it simulates the same twice, whatever the order of its runs.
    from kbt.parse import parse_tree

    tree = read_tree(str(ROOT / "trees/paper_fig5.bt"))
    if "initial_density" in over:  # Fig 5 does not read the density: a tree that turns while it is high
        tree = parse_tree("selm2(seqm2(ifgecon(density, 0.5), ml()), mf())")
    before = simulate(tree, _world(**base), 4, range(12))
    w = _world(**base, **over)
    got = simulate(tree, w, 4, range(12))
    assert [(r.food, r.pickups) for r in got] != [(r.food, r.pickups) for r in before]
    again = simulate(tree, w, 4, [11, 3, 0])
    assert [(r.food, r.pickups) for r in again] == [(got[i].food, got[i].pickups) for i in (11, 3, 0)]
    assert not_simulated(w) == []


def test_kilobox_defaults_leave_the_paper_world_alone():
    # The kilobox parameters at their defaults, given explicitly, change nothing.
    tree = read_tree(str(ROOT / "trees/paper_fig5.bt"))
    plain = simulate(tree, _world(test_length=100.0), 2, range(6))
    explicit = simulate(tree, _world(test_length=100.0, start_poses=[], kilotick=0.0, clock_rate_sd=0.0,
                                     region_filter="median", initial_density=0.0, distance_resolution=0.0,
                                     gradient_ties="shortest", hops_without_messages="limit",
                                     wall_radius=0.0), 2, range(6))
    assert [(r.food, r.pickups) for r in plain] == [(r.food, r.pickups) for r in explicit]


def test_clock_mode_refuses_to_record():
    with pytest.raises(UsageError, match="not supported with kilotick > 0"):
        simulate(read_tree(str(ROOT / "trees/forward.bt")), _world(kilotick=0.032768, test_length=2.0), 0,
                 [0], record=True)


def test_restitution_bounces_only_above_the_threshold():
    # A disc driven into the right wall: at 0.05 m/s it hits at 0.0375 and bounces back with
    # restitution; at a kilobot's 0.008 m/s it never approaches faster than Box2D's 0.01 m/s.
    import numpy as np

    from kbt.sim.native import Arena

    def after(e: float, goal: float) -> list[float]:
        arena = Arena(_world(restitution=e), [(1.5 - 0.016 - 0.004, 0.0)], [0.0])
        out = []
        for _ in range(8):
            arena.step(np.array([[goal, 0.0, 0.0]]))
            out.append(float(arena.state()[0, 3]))
        return out

    hit0, hit = after(0.0, 0.05), after(0.1, 0.05)
    assert hit0[:2] == hit[:2] == pytest.approx([0.025, 0.0375])  # the same until they touch
    assert abs(hit0[2]) < 1e-12 and hit[2] < -0.003  # inelastic against bouncing back
    assert after(0.1, 0.008) == after(0.0, 0.008)
