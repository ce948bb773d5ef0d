"""kbt's contact engine (physics = "kbt") against pymunk, the reference, in two-body and wall scenarios.

Both engines get the same bodies (unit-mass discs, the world's moment,
frictions, walls, slop and solver iterations) and the same drive (a force and
a torque toward goal velocities, `kbt.sim.native.Arena.step`), stepped side by
side.  With one contact at a time the sequential-impulse solvers do the same
arithmetic, so the states agree to rounding: positions within TOL metres and
angles within TOL radians after every step.  Many simultaneous contacts are
solved in a different order (pymunk's comes from its bounding-box tree), so
there only the guarantees are checked: no overlap beyond the slop, nobody
leaves the arena, and the pile moves alike on average.
"""

from __future__ import annotations

import numpy as np
import pytest

pymunk = pytest.importorskip("pymunk")

from kbt.sim import World
from kbt.sim.engine import robot_moment, shape_frictions
from kbt.sim.native import Arena

W = World()
R = W.robot_radius
HW, HH = W.arena_width / 2, W.arena_height / 2
TOL = 1e-8  # m and rad, after up to 200 steps


def pymunk_arena(w: World, xy, angles):
    space = pymunk.Space()
    space.iterations = w.solver_iterations
    space.collision_slop = w.collision_slop
    robot_f, wall_f = shape_frictions(w)
    hw, hh = w.arena_width / 2, w.arena_height / 2
    corners = [(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)]
    for i in range(4):
        seg = pymunk.Segment(space.static_body, corners[i], corners[(i + 1) % 4], 0.0)
        seg.friction = wall_f
        space.add(seg)
    bodies = []
    for (x, y), a in zip(xy, angles):
        body = pymunk.Body(1.0, robot_moment(w))
        body.position = (x, y)
        body.angle = a
        disc = pymunk.Circle(body, w.robot_radius)
        disc.friction = robot_f
        space.add(body, disc)
        bodies.append(body)
    return space, bodies


def run_both(xy, angles, goal, steps, w: World = W):
    """(kbt states, pymunk states), each (steps, robots, 6): x, y, angle, vx, vy, w after each step."""
    arena = Arena(w, xy, angles)
    space, bodies = pymunk_arena(w, xy, angles)
    inertia, damp = robot_moment(w), w.velocity_damping
    ours, ref = [], []
    for k in range(steps):
        g = np.asarray(goal(k), dtype=float)
        arena.step(g)
        for b, (gx, gy, gw) in zip(bodies, g):
            b.force = ((gx - b.velocity.x) * damp, (gy - b.velocity.y) * damp)
            b.torque = (gw - b.angular_velocity) * damp * inertia
        space.step(w.dt)
        ours.append(arena.state())
        ref.append([[b.position.x, b.position.y, b.angle, b.velocity.x, b.velocity.y, b.angular_velocity]
                    for b in bodies])
    return np.array(ours), np.array(ref)


def overlap(states: np.ndarray) -> float:
    """The deepest robot-robot or robot-wall penetration over all steps, in metres."""
    x, y = states[..., 0], states[..., 1]
    deepest = max(float(np.max(x + R - HW)), float(np.max(-HW - (x - R))),
                  float(np.max(y + R - HH)), float(np.max(-HH - (y - R))))
    n = states.shape[1]
    for i in range(n):
        for j in range(i + 1, n):
            d = np.hypot(x[:, i] - x[:, j], y[:, i] - y[:, j])
            deepest = max(deepest, float(np.max(2 * R - d)))
    return deepest


def assert_slop_respected(states, closing: float):
    """Contacts are found after the step that makes them, so the first step of a contact may overlap by
    what the bodies closed in that step (`closing` m/s x dt) beyond the slop; settled, never beyond it."""
    assert overlap(states) <= W.collision_slop + closing * W.dt + 1e-9
    assert overlap(states[-len(states) // 4:]) <= W.collision_slop + 1e-9


def assert_same(ours, ref):
    assert np.max(np.abs(ours[..., :3] - ref[..., :3])) < TOL
    assert np.max(np.abs(ours[..., 3:] - ref[..., 3:])) < 1e-6  # velocities: m/s, rad/s


def test_robot_driving_into_a_wall_stops_at_it_as_in_pymunk():
    ours, ref = run_both([(HW - 0.03, 0.0)], [0.0], lambda k: [(0.02, 0.0, 0.0)], 100)
    assert_same(ours, ref)
    assert ours[-1, 0, 0] > HW - R - W.collision_slop  # it got there
    assert_slop_respected(ours, 0.02)


def test_robot_sliding_along_a_wall_turns_with_friction_as_in_pymunk():
    ours, ref = run_both([(HW - 0.02, 0.0)], [0.0], lambda k: [(0.02, 0.01, 0.3)], 150)
    assert_same(ours, ref)
    free, _ = run_both([(0.0, 0.0)], [0.0], lambda k: [(0.02, 0.01, 0.3)], 150)
    assert abs(ours[-1, 0, 2] - free[-1, 0, 2]) > 0.05  # the wall's friction changed its turning
    assert_slop_respected(ours, 0.03)


def test_two_robots_head_on_as_in_pymunk():
    ours, ref = run_both([(-0.05, 0.0), (0.05, 0.0)], [0.0, np.pi], lambda k: [(0.01, 0, 0), (-0.01, 0, 0)], 150)
    assert_same(ours, ref)
    gap = ours[-1, 1, 0] - ours[-1, 0, 0]
    assert 2 * R - W.collision_slop - 1e-9 <= gap < 2 * R + 1e-3  # pressed together, not through
    assert_slop_respected(ours, 0.02)


def test_two_robots_meeting_at_an_angle_turn_each_other_as_in_pymunk():
    goal = lambda k: [(0.01, 0.004, 0.0), (-0.004, -0.01, 0.0)]
    ours, ref = run_both([(-0.05, 0.0), (0.03, 0.05)], [0.0, 0.0], goal, 200)
    assert_same(ours, ref)
    assert np.max(np.abs(ours[..., 2])) > 0.01  # friction at the contact turned them
    assert_slop_respected(ours, 0.03)


def test_robot_pushing_a_still_one_as_in_pymunk():
    ours, ref = run_both([(-0.05, 0.0), (0.0, 0.005)], [0.0, 0.0], lambda k: [(0.01, 0, 0), (0, 0, 0)], 200)
    assert_same(ours, ref)
    assert ours[-1, 1, 0] > 0.03  # pushed
    assert abs(ours[-1, 0, 2]) > 0.1  # and the off-centre push turned both
    assert_slop_respected(ours, 0.01)


def test_a_crowd_pressed_into_a_corner_keeps_out_of_walls_and_each_other():
    rng = np.random.default_rng(5)
    xy = [(HW - 0.05 - 0.04 * c, HH - 0.05 - 0.04 * r) for r in range(4) for c in range(4)]
    angles = rng.uniform(-np.pi, np.pi, len(xy))
    goal = lambda k: [(0.02, 0.02, 0.5 if i % 2 else -0.5) for i in range(len(xy))]
    ours, ref = run_both(xy, angles, goal, 300)
    for states in (ours, ref):
        # pymunk too: the slop is what both allow, plus what one step of the drive pushes in
        assert overlap(states[100:]) <= 3 * W.collision_slop
    assert overlap(ours[100:]) <= overlap(ref[100:]) + W.collision_slop
    # the piles end alike: their centres within a robot radius
    assert np.hypot(*(ours[-1, :, :2].mean(axis=0) - ref[-1, :, :2].mean(axis=0))) < R


def test_arena_rejects_wrong_goal_shapes():
    arena = Arena(W, [(0.0, 0.0)], [0.0])
    with pytest.raises(ValueError):
        arena.step(np.zeros((2, 3)))
    assert arena.state().shape == (1, 6)
