"""Engine-independent properties of the simulator, through the public API only
(`kbt.sim.simulate`, `evaluate`, `World`, `RunResult`, `Trajectory`), so that
they hold for any engine behind it.

- Sensor direction: a lone robot driving straight out of the nest, checked
  against the geometry of its recorded trajectory.  REFERENCE section 3: in a
  region the hop distance is 0, elsewhere (alone: no messages) 500 mm;
  deltas are differences of consecutive 5-tick moving averages.  So entering
  food makes `delta_dist_food` negative for exactly 5 ticks, and leaving the
  nest makes `delta_dist_nest` positive for 5 ticks.  A tree that turns only on
  one sign, and its mirror image, must then behave as the geometry says.
- Run independence: run i's result is the same alone or with any other runs,
  and different runs (not only within one batch of 10) differ.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kbt.io import read_tree
from kbt.parse import parse_tree
from kbt.sim import World, evaluate, simulate

QUIET = {"linear_noise": 0.0, "angular_noise": 0.0, "linear_bias": 0.0, "angular_bias": 0.0}
LONE = World(grid_cols=1, grid_rows=1, test_length=60.0, **QUIET)
ENGINES = ("kbt", "pymunk")  # the default engine and the pymunk reference: both must pass
engines = pytest.mark.parametrize("physics", ENGINES)
FIG5 = read_tree("trees/paper_fig5.bt")
SHORT = World(test_length=60.0)


def lone_runs(text: str, physics: str, runs=range(4)):
    """(radius from the arena centre, motor) per tick for the lone robot of each run."""
    out = []
    world = dataclasses.replace(LONE, physics=physics)
    for res in simulate(parse_tree(text), world, 0, runs, record=True):
        t = res.trajectory
        assert t.x.shape[1] == 1
        out.append((np.hypot(t.x[:, 0], t.y[:, 0]), t.motor[:, 0], res))
    return out


def first(mask: np.ndarray) -> int:
    assert mask.any()
    return int(np.argmax(mask))


# A turn while the sensor shows one sign, otherwise straight ahead.
TURN_WHEN = "selm2(seqm2({cond}, ml()), mf())"
FOOD_NEAR = "ifltcon(delta_dist_food, 0.0)"  # distance to food falling
FOOD_FAR = "iflt(0.0, delta_dist_food)"  # distance to food rising
NEST_NEAR = "ifltcon(delta_dist_nest, 0.0)"
NEST_FAR = "iflt(0.0, delta_dist_nest)"
WINDOW = LONE.smoothing_window  # ticks a step change stays in the moving-average delta
LAG = 0.02  # m: the region sensor's median filter lags (7 samples at 8 Hz, at 8 mm/s)


@engines
def test_entering_food_makes_the_food_distance_fall(physics):
    for radius, motor, res in lone_runs(TURN_WHEN.format(cond=FOOD_NEAR), physics):
        entered = first(radius > LONE.food_radius)
        turns = np.flatnonzero(motor == 1)
        assert len(turns) == WINDOW, (res.run, turns)
        assert np.all(np.diff(turns) == 1) and turns[0] >= entered  # one turn, once inside the food
        assert LONE.food_radius < radius[turns[0]] < LONE.food_radius + LAG
        assert res.pickups == 1  # the same sensor event picked food up


@engines
def test_entering_food_drops_the_distance_by_far_distance_over_the_window(physics):
    # 500 mm leaves the 5-tick average a fifth at a time: each delta is -0.1 m.
    step = LONE.far_distance / WINDOW
    for threshold, fires in ((-step * 0.999, WINDOW), (-step * 1.001, 0)):
        cond = f"ifltcon(delta_dist_food, {threshold!r})"
        for _, motor, res in lone_runs(TURN_WHEN.format(cond=cond), physics, runs=[0]):
            assert int(np.sum(motor == 1)) == fires, (threshold, res.run)


@engines
def test_the_mirrored_food_condition_never_fires_on_the_way_in(physics):
    for radius, motor, res in lone_runs(TURN_WHEN.format(cond=FOOD_FAR), physics):
        assert radius[-1] > LONE.food_radius + 0.1 and res.pickups == 1  # it did get there
        assert not np.any(motor == 1), res.run  # ...and the distance never rose


@engines
def test_leaving_the_nest_makes_the_nest_distance_rise(physics):
    for radius, motor, res in lone_runs(TURN_WHEN.format(cond=NEST_FAR), physics):
        left = first(radius > LONE.nest_radius)
        turns = np.flatnonzero(motor == 1)
        assert len(turns) == WINDOW and np.all(np.diff(turns) == 1), (res.run, turns)
        assert turns[0] >= left and LONE.nest_radius < radius[turns[0]] < LONE.nest_radius + LAG


@engines
def test_the_nest_distance_falls_only_while_the_start_fills_its_average(physics):
    # In the nest from the start: 0 mm enters an average that starts at 500 mm,
    # so the first 5 ticks see the distance fall, and never again on the way out.
    for radius, motor, res in lone_runs(TURN_WHEN.format(cond=NEST_NEAR), physics):
        assert list(np.flatnonzero(motor == 1)) == list(range(WINDOW)), res.run
        assert radius[WINDOW - 1] < LONE.nest_radius


# --------------------------------------------------------------------------
# Run independence


def _key(res):
    t = res.trajectory
    return (res.food, res.pickups, res.fitness, t.x.tobytes(), t.y.tobytes(), t.heading.tobytes(),
            t.motor.tobytes(), t.carrying.tobytes(), t.time.tobytes())


def test_a_run_is_the_same_alone_and_with_any_other_runs():
    runs = [0, 9, 10, 13, 27]
    together = {r.run: _key(r) for r in simulate(FIG5, SHORT, 5, range(30), record=True)}
    for i in runs:
        (alone,) = simulate(FIG5, SHORT, 5, [i], record=True)
        assert alone.run == i and _key(alone) == together[i], i
    mixed = simulate(FIG5, SHORT, 5, [27, 0, 13], record=True)
    assert [r.run for r in mixed] == [27, 0, 13]
    assert [_key(r) for r in mixed] == [together[27], together[0], together[13]]


def test_every_run_and_every_seed_starts_differently():
    # 30 runs (three batches of 10) of one seed, and the same runs of another:
    # no two share a starting configuration (headings, control phases).
    starts = {}
    for seed in (0, 1):
        for res in simulate(parse_tree("successl()"), World(test_length=2.0), seed, range(30), record=True):
            t = res.trajectory
            starts[(seed, res.run)] = (t.heading[0].tobytes(), t.time[0].tobytes())
    assert len(set(starts.values())) == len(starts)
    a = simulate(FIG5, SHORT, 0, range(30))
    assert len({(r.food, r.pickups) for r in a}) > 3
    assert [r.pickups for r in a[:10]] != [r.pickups for r in a[10:20]] != [r.pickups for r in a[20:]]


def test_evaluate_is_the_mean_of_independently_simulated_runs():
    runs = [2, 11, 17]
    singles = [simulate(FIG5, SHORT, 3, [i])[0].fitness for i in runs]
    assert evaluate(FIG5, SHORT, 3, runs) == float(np.mean(singles))
    assert len(set(singles)) > 1  # not a degenerate mean


def test_evaluate_honours_world_runs():
    w = World(test_length=60.0, runs=3)
    assert evaluate(FIG5, w, 3) == float(np.mean([r.fitness for r in simulate(FIG5, w, 3, range(3))]))
