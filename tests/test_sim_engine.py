"""The pymunk engine (physics = "pymunk", the reference): determinism, conservation and sanity, and its
parts checked directly.  kbt's engine has its own tests (tests/test_sim_native.py, test_sim_contacts.py)."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pymunk
import pytest

from kbt.io import read_tree
from kbt.nodes import Prob, Seq, walk
from kbt.parse import parse_tree
from kbt.randtree import random_tree
from kbt.resources import resources
from kbt.sim import World as _World
from kbt.sim import _kernels as K
from kbt.sim import evaluate, simulate
from kbt.sim.engine import Batch


def World(**kw) -> _World:  # noqa: N802: every world here is the pymunk engine's
    return _World(**{"physics": "pymunk", **kw})


FIG5 = read_tree("trees/paper_fig5.bt")
FORWARD = read_tree("trees/forward.bt")
SHORT = World(test_length=60.0)
QUIET = {"linear_noise": 0.0, "angular_noise": 0.0, "linear_bias": 0.0, "angular_bias": 0.0}


def tree(text: str):
    return parse_tree(text, "<test>")


# --------------------------------------------------------------------------
# Determinism


def test_run_result_depends_only_on_tree_world_seed_and_index():
    alone = simulate(FIG5, SHORT, 7, [3])[0]
    assert simulate(FIG5, SHORT, 7, range(10))[3] == alone
    assert simulate(FIG5, SHORT, 7, range(20))[3] == alone
    assert simulate(FIG5, SHORT, 7, [12, 3, 3])[1:] == [alone, alone]


def test_batch_size_is_a_world_parameter_and_batches_stay_fixed():
    w = World(test_length=60.0, batch=4)
    assert simulate(FIG5, w, 1, [5]) == [simulate(FIG5, w, 1, range(8))[5]]


def test_seeds_and_runs_differ():
    a = simulate(FORWARD, SHORT, 0, range(10))
    b = simulate(FORWARD, SHORT, 1, range(10))
    assert [r.pickups for r in a] != [r.pickups for r in b]
    assert len({(r.food, r.pickups) for r in a}) > 1


def test_recording_does_not_change_results():
    plain = simulate(FIG5, SHORT, 2, range(10))
    rec = simulate(FIG5, SHORT, 2, range(10), record=True)
    assert [(r.food, r.pickups) for r in rec] == [(r.food, r.pickups) for r in plain]
    t = rec[0].trajectory
    assert t.x.shape == (SHORT.n_steps // SHORT.tick_steps, SHORT.n_robots)


def test_evaluate_is_mean_fitness():
    # Against runs simulated apart from the call evaluate makes (grouped
    # differently, or one at a time), where the runs' fitness values differ.
    wider = [r.fitness for r in simulate(FIG5, SHORT, 4, range(20))]
    assert len(set(wider[:10])) > 2
    assert evaluate(FIG5, SHORT, 4) == float(np.mean(wider[:10]))
    singles = [simulate(FIG5, SHORT, 4, [i])[0].fitness for i in (3, 13)]
    assert evaluate(FIG5, SHORT, 4, [3, 13]) == float(np.mean(singles)) == float(np.mean([wider[3], wider[13]]))


# --------------------------------------------------------------------------
# Conservation and sanity


def test_robots_that_never_move_collect_nothing():
    for text in ("successl()", "seqm2(ifgecon(carrying_food, 2.0), mf())"):
        res = simulate(tree(text), World(test_length=120.0), 0, range(10), record=True)
        assert all(r.food == 0 and r.pickups == 0 and r.fitness == 0 for r in res)
        t = res[0].trajectory
        assert np.all(t.motor == 0)
        assert np.ptp(t.x, axis=0).max() < 1e-9 and np.ptp(t.y, axis=0).max() < 1e-9


def test_food_never_exceeds_pickups_and_fitness_is_derated():
    rng = random.Random(5)
    for _ in range(6):
        t = random_tree(rng, max_depth=5, max_arity=4)
        k = resources(t).k
        for r in simulate(t, SHORT, rng.randrange(100), range(10)):
            assert 0 <= r.food <= r.pickups <= r.food + SHORT.n_robots
            assert r.fitness == pytest.approx(k * r.food / SHORT.food_max)


def test_oversized_tree_is_derated():
    big = Seq(tuple(FIG5 for _ in range(8)))  # 971 bytes: r_usage 0.95
    k = resources(big).k
    assert 0.0 < k < 0.5
    res = simulate(big, World(), 0, [0])[0]
    assert res.food > 0 and res.fitness == pytest.approx(k * res.food / 300.0)
    huge = Seq(tuple(FIG5 for _ in range(9)))  # over the 1024-byte budget
    assert resources(huge).k == 0.0 and simulate(huge, SHORT, 0, [0])[0].fitness == 0.0


@pytest.mark.parametrize("t", [FORWARD, FIG5], ids=["forward", "fig5"])
def test_robots_stay_in_the_arena_and_apart(t):
    w = World()
    sim = Batch(t, w, 3, range(10))
    hw, hh, r = w.arena_width / 2, w.arena_height / 2, w.robot_radius
    # pymunk lets bodies overlap by the collision slop (0.5 mm) and corrects deeper
    # overlaps over a few steps: crowds pushing on a robot reach about 1.5 mm.
    tol = 2e-3
    worst_wall, worst_overlap = 0.0, 0.0
    while sim.step_index < w.n_steps:
        sim.advance(20)
        pose = sim.poses()
        for b in range(10):
            x, y = pose[b * 25:(b + 1) * 25, 1], pose[b * 25:(b + 1) * 25, 2]
            worst_wall = max(worst_wall, np.max(np.abs(x) - (hw - r)), np.max(np.abs(y) - (hh - r)))
            d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
            d[np.diag_indices(25)] = np.inf
            worst_overlap = max(worst_overlap, 2 * r - d.min())
    assert worst_wall < tol
    assert worst_overlap < tol


# --------------------------------------------------------------------------
# Motion


def lone_mover(text: str, **kw) -> Batch:
    """One robot, noise and bias off, ticking at phase 0."""
    sim = Batch(tree(text), World(grid_cols=1, grid_rows=1, batch=1, **QUIET, **kw), 0, [0])
    sim.ist[K.I_PHASE, 0] = 0
    sim.groups = [np.array([0]) if p == 0 else np.array([], dtype=np.int64) for p in range(len(sim.groups))]
    return sim


def body_frame_velocity(sim: Batch) -> tuple[float, float, float]:
    """(ahead, to the left, angular) velocity of robot 0 now."""
    (body, *_) = sim.space.bodies
    c, s = math.cos(body.angle), math.sin(body.angle)
    vx, vy = body.velocity
    return vx * c + vy * s, -vx * s + vy * c, body.angular_velocity


def test_forward_kinematics_and_velocity_lag():
    w = World(grid_cols=1, grid_rows=1, batch=1, test_length=50.0, **QUIET)
    fwd = simulate(tree("mf()"), w, 0, [0], record=True)[0].trajectory
    steps = np.hypot(np.diff(fwd.x[:, 0]), np.diff(fwd.y[:, 0]))
    # The motors pull the velocity halfway to its goal each step: settled after 20 steps.
    assert steps[5:] == pytest.approx(w.forward_speed / w.control_rate)
    assert np.ptp(fwd.heading) == 0.0
    sim = lone_mover("mf()")
    for k in range(1, 5):  # velocity_damping x dt = 0.5: the error halves every step, from rest
        sim.advance(1)
        ahead, side, omega = body_frame_velocity(sim)
        assert ahead == pytest.approx(w.forward_speed * (1 - 0.5**k), rel=1e-9)
        assert abs(side) < 1e-15 and omega == 0.0


@pytest.mark.parametrize("text, sign", [("ml()", 1.0), ("mr()", -1.0)])
def test_turn_kinematics(text, sign):
    # velocity_damping = physics_rate reaches the goal in one step: the goal itself is seen.
    sim = lone_mover(text, velocity_damping=10.0)
    w = sim.world
    sim.advance(3)
    ahead, side, omega = body_frame_velocity(sim)
    # Two-wheel kinematics: half the forward speed ahead, and the centre swinging
    # sideways about the turning point turn_centre_offset behind it.
    assert ahead == pytest.approx(w.turn_forward_speed, rel=1e-9)
    assert ahead == pytest.approx(w.forward_speed / 2)
    assert side == pytest.approx(sign * w.turn_centre_offset * w.turn_speed, rel=1e-9)
    assert omega == pytest.approx(sign * w.turn_speed, rel=1e-12)
    # So the centre circles a point to that side, at radius speed / turn_speed.
    speed = math.hypot(w.turn_forward_speed, w.turn_centre_offset * w.turn_speed)
    (body, *_) = sim.space.bodies
    a, (x0, y0) = body.angle, body.position
    xs, ys = [], []
    for _ in range(40):
        sim.advance(1)
        xs.append(body.position.x)
        ys.append(body.position.y)
    x, y = np.array(xs), np.array(ys)
    (cx, cy, _), *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), x**2 + y**2, rcond=None)
    cx, cy = cx / 2, cy / 2
    assert np.hypot(x - cx, y - cy) == pytest.approx(speed / w.turn_speed, rel=1e-3)
    # Where that circle's centre lies, in the robot's frame: each step moves the body
    # by dt u (u the body-frame velocity) and turns it by d, so the path is a regular
    # polygon whose centre is dt u / 2 ahead plus dt u turned left by 90 degrees over
    # 2 tan(d / 2); that tends to (-offset, v / omega), the point that stands still.
    dt, d = w.dt, sign * w.turn_speed * w.dt
    ux, uy = w.turn_forward_speed, sign * w.turn_centre_offset * w.turn_speed
    k = dt / (2 * math.tan(d / 2))
    c, s = math.cos(a), math.sin(a)
    dx, dy = cx - x0, cy - y0
    assert (dx * c + dy * s, -dx * s + dy * c) == pytest.approx((dt * ux / 2 - k * uy, dt * uy / 2 + k * ux), abs=1e-7)
    assert (-k * uy, k * ux) == pytest.approx((-w.turn_centre_offset, sign * w.turn_forward_speed / w.turn_speed),
                                              rel=1e-3)


def test_default_turn_settles_to_the_same_circle():
    w = World(grid_cols=1, grid_rows=1, batch=1, test_length=50.0, **QUIET)
    left = simulate(tree("ml()"), w, 0, [0], record=True)[0].trajectory
    assert np.diff(left.heading[5:, 0]) == pytest.approx(w.turn_speed / w.control_rate)
    x, y = left.x[5:, 0], left.y[5:, 0]
    (cx, cy, _), *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), x**2 + y**2, rcond=None)
    radius = math.hypot(w.turn_forward_speed, w.turn_centre_offset * w.turn_speed) / w.turn_speed
    # The lag shrinks a velocity that turns 0.055 rad a step by 0.3%.
    assert np.hypot(x - cx / 2, y - cy / 2) == pytest.approx(radius, rel=5e-3)


def test_bias_makes_a_forward_robot_circle():
    # (In a big arena: at a wall, friction would hold it facing the wall.)
    w = World(grid_cols=1, grid_rows=1, batch=1, test_length=300.0, linear_noise=0.0, angular_noise=0.0,
              arena_width=6.0, arena_height=6.0)
    t = simulate(tree("mf()"), w, 0, [0], record=True)[0].trajectory
    assert np.abs(t.x).max() < 2.9 and np.abs(t.y).max() < 2.9
    turn_rate = np.diff(t.heading[:, 0]) * w.control_rate
    assert np.ptp(turn_rate[10:]) < 1e-9 and abs(turn_rate[50]) > 0


def head_on(offset: float, **kw) -> Batch:
    """Two robots driving at each other, their paths `offset` apart sideways."""
    w = World(grid_cols=2, grid_rows=1, batch=1, grid_spacing=0.04, **QUIET, **kw)
    sim = Batch(tree("mf()"), w, 0, [0])
    for r, (body, y, a) in enumerate(zip(sim.space.bodies, (0.0, offset), (0.0, math.pi))):
        body.position, body.angle = (-0.02 + 0.04 * r, y), a
        sim.fst[K.F_ANGLE, r], sim.fst[K.F_COS, r], sim.fst[K.F_SIN, r] = a, math.cos(a), math.sin(a)
    return sim


def test_friction_lets_contacts_turn_robots():
    # Their motors never turn them, so only the contact can: with friction it
    # locks the pair, which spins as one body; without, they slide past.
    sim = head_on(0.008)
    sim.advance(100)
    a0, a1 = (b.angle for b in list(sim.space.bodies)[:2])
    assert abs(a0) > 0.3 and abs(a1 - math.pi) > 0.3
    assert math.dist(*(b.position for b in list(sim.space.bodies)[:2])) < 2 * sim.world.robot_radius + 1e-3
    slippery = head_on(0.008, robot_friction=0.0, wall_friction=0.0)
    slippery.advance(100)
    # (A contact on a disc acts through its centre; pymunk's rounding leaves 1e-17.)
    assert [b.angle for b in list(slippery.space.bodies)[:2]] == pytest.approx([0.0, math.pi], abs=1e-12)
    assert math.dist(*(b.position for b in list(slippery.space.bodies)[:2])) > 0.05  # slid past


def test_shape_frictions_give_the_pair_coefficients():
    w = World(robot_friction=0.7, wall_friction=0.3)
    sim = Batch(FORWARD, dataclasses.replace(w, grid_cols=1, grid_rows=1, batch=1), 0, [0])
    (robot,) = [s for s in sim.space.shapes if s.body.body_type == pymunk.Body.DYNAMIC]
    walls = [s for s in sim.space.shapes if s.body.body_type == pymunk.Body.STATIC]
    assert len(walls) == 4 and robot.friction**2 == pytest.approx(0.7)
    assert all(robot.friction * s.friction == pytest.approx(0.3) for s in walls)
    assert robot.body.moment == pytest.approx(robot.body.mass * w.robot_radius**2 / 2)


# --------------------------------------------------------------------------
# The blackboard a robot sees


def lone(text: str = "successl()", **kw) -> Batch:
    return Batch(tree(text), World(grid_cols=1, grid_rows=1, batch=1, **QUIET, **kw), 0, [0])


def test_lone_robot_in_the_nest_sees_its_distance_fall():
    sim = lone()
    sim.advance(sim.world.tick_steps)  # exactly one tick
    bb = sim.bb[0]
    assert list(bb[3:6]) == [0.0, 0.0, 0.0]  # no signal, no food, not carrying
    assert bb[6] == 0.0 and bb[7] == 0.0  # alone: no density
    assert bb[8] == 0.0  # no food gradient: 500 mm throughout
    assert bb[9] == np.float32(-0.1)  # in the nest: 0 mm enters the 5-tick average of 500 mm
    sim.advance(4 * sim.world.tick_steps)
    assert sim.bb[0, 9] == np.float32(-0.1)
    sim.advance(sim.world.tick_steps)
    assert sim.bb[0, 9] == 0.0  # the average reached 0


def pair(distance: float, **kw) -> Batch:
    w = World(grid_cols=2, grid_rows=1, batch=1, grid_spacing=distance, reception_prob=1.0, **QUIET, **kw)
    return Batch(tree("seqm2(set(send_signal, 1.0), successl())"), w, 0, [0])


def test_density_and_signal_from_a_neighbour():
    sim = pair(0.05)
    sim.advance(12 * sim.world.tick_steps)
    expected = 1.0 / (math.pi * 0.05**2) / 1000.0
    assert sim.bb[:, 6] == pytest.approx(expected, rel=1e-6)
    assert list(sim.bb[:, 7]) == [0.0, 0.0]
    assert list(sim.bb[:, 3]) == [1.0, 1.0]


def test_no_messages_beyond_range():
    sim = pair(0.117)
    sim.advance(12 * sim.world.tick_steps)
    assert list(sim.bb[:, 3]) == [0.0, 0.0] and list(sim.bb[:, 6]) == [0.0, 0.0]


def test_gradient_rule():
    assert K.gradient(True, True, 2, 0.3, 7, 0.5) == (0, 0.0)
    assert K.gradient(False, True, 2, 0.3, 7, 0.5) == (3, 0.3)
    assert K.gradient(False, True, 6, 0.3, 7, 0.5) == (7, 0.3)
    assert K.gradient(False, True, 7, 0.3, 7, 0.5) == (7, 0.5)
    assert K.gradient(False, False, K.NO_HOPS, math.inf, 7, 0.5) == (7, 0.5)


def test_median_filter():
    sense = np.array([[2, 2, 2, 0, 0, 0, 1], [2, 2, 2, 2, 0, 0, 0], [0, 0, 0, 0, 2, 2, 2],
                      [1, 1, 0, 0, 0, 2, 2]], dtype=np.int8)
    assert [K.median_region(sense, r) for r in range(4)] == [K.GAP, K.FOOD, K.NEST, K.GAP]


# --------------------------------------------------------------------------
# Messages, through the send kernel itself


def message_setup(xs, reception_prob=1.0):
    n = len(xs)
    w = World(grid_cols=n, grid_rows=1, batch=1, reception_prob=reception_prob)
    sim = Batch(tree("mf()"), w, 0, [0])
    pos = np.zeros(n * K.POS_STRIDE)
    pos[K.POS_X::K.POS_STRIDE] = xs
    return sim, pos


def test_send_reaches_only_robots_in_range():
    sim, pos = message_setup([0.0, 0.05, 0.116, 0.1161, -0.3])
    sim.ist[K.I_HOPS_F, 0], sim.fst[K.F_DIST_F, 0] = 2, 0.2
    K.send(0, 10, pos, sim.ist, sim.fst, sim.inbox, sim.keys, sim.P)
    heard = sim.inbox[:, K.B_HEARD]  # from robot 0
    assert heard[1] == pytest.approx(0.05) and heard[2] == pytest.approx(0.116)
    assert heard[3] == -1.0 and heard[4] == -1.0 and heard[0] == -1.0
    assert list(sim.inbox[:, K.B_ANY]) == [0, 1, 1, 0, 0]
    assert sim.inbox[1, K.B_HOPS_F] == 2 and sim.inbox[1, K.B_DIST_F] == pytest.approx(0.25)
    assert sim.inbox[3, K.B_HOPS_F] == K.NO_HOPS


def test_out_of_range_is_never_received_at_random_positions():
    rng = np.random.default_rng(0)
    n = 12
    for trial in range(200):
        xs = rng.uniform(-0.3, 0.3, n)
        sim, pos = message_setup(np.zeros(n), reception_prob=float(rng.choice([0.5, 0.95, 1.0])))
        pos[K.POS_X::K.POS_STRIDE] = xs
        pos[K.POS_Y::K.POS_STRIDE] = rng.uniform(-0.3, 0.3, n)
        for sender in range(n):
            K.send(sender, trial, pos, sim.ist, sim.fst, sim.inbox, sim.keys, sim.P)
        x, y = pos[K.POS_X::K.POS_STRIDE], pos[K.POS_Y::K.POS_STRIDE]
        d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
        far = d > sim.world.message_range
        heard = sim.inbox[:, K.B_HEARD:]
        assert np.all(heard[far] == -1.0)
        near = ~far & ~np.eye(n, dtype=bool)
        got = heard[near]
        assert np.all((got == -1.0) | np.isclose(got, d[near]))


def test_reception_probability():
    sim, pos = message_setup([0.0, 0.05], reception_prob=0.95)
    got = 0
    for step in range(4000):
        K.clear_inbox(sim.inbox, 1)
        K.send(0, step, pos, sim.ist, sim.fst, sim.inbox, sim.keys, sim.P)
        got += sim.inbox[1, K.B_HEARD] >= 0
    assert abs(got / 4000 - 0.95) < 0.015


def test_best_offer_is_fewest_hops_then_shortest_distance():
    sim, pos = message_setup([0.0, 0.05, 0.1])
    sim.ist[K.I_HOPS_F, 1], sim.fst[K.F_DIST_F, 1] = 3, 0.10
    sim.ist[K.I_HOPS_F, 2], sim.fst[K.F_DIST_F, 2] = 3, 0.02
    for s in (1, 2):
        K.send(s, 0, pos, sim.ist, sim.fst, sim.inbox, sim.keys, sim.P)
    assert sim.inbox[0, K.B_HOPS_F] == 3 and sim.inbox[0, K.B_DIST_F] == pytest.approx(0.12)
    sim.ist[K.I_HOPS_F, 1] = 2
    K.send(1, 1, pos, sim.ist, sim.fst, sim.inbox, sim.keys, sim.P)
    assert sim.inbox[0, K.B_HOPS_F] == 2 and sim.inbox[0, K.B_DIST_F] == pytest.approx(0.15)


# --------------------------------------------------------------------------
# probm draws


def test_probm_draws_are_uniform_and_per_robot():
    t = tree("probm2(0.5, mf(), ml())")
    assert [n for n in walk(t) if isinstance(n, Prob)]
    w = World(test_length=100.0, **QUIET)
    res = simulate(t, w, 0, [0], record=True)[0].trajectory
    forward = (res.motor[1:] == 3).mean()
    assert abs(forward - 0.5) < 0.03
    assert len({tuple(res.motor[1:20, r]) for r in range(25)}) > 20
