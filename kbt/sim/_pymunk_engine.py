"""The pymunk engine (world parameter `physics = "pymunk"`): `Batch`, see kbt.sim.engine.

Imported on first use (kbt.sim.engine's `run_batch`, or `kbt.sim.engine.Batch`), so
that kbt's own engine, which needs neither pymunk nor numpy, runs without them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..nodes import N_ENTRIES, Node
from ..resources import resources
from .engine import RunResult, Trajectory, robot_moment, run_rng, shape_frictions, start_positions
from .world import World

ARENA_GAP = 1.0  # m of empty floor between neighbouring arenas in a batch


def _pymunk():
    """pymunk, pymunk.batch and the record layouts (imported only by the pymunk engine)."""
    import pymunk
    import pymunk.batch as pb

    F = pb.BodyFields
    return pymunk, pb, F, F.ANGLE | F.POSITION | F.VELOCITY | F.ANGULAR_VELOCITY, F.FORCE | F.TORQUE


def _check_layout() -> None:
    # The kernels index these records directly; fail loudly if pymunk changes its packing.
    from . import _kernels as K

    _, pb, _F, _GET, _SET = _pymunk()

    g, s = pb.get_body_layout(_GET), pb.get_body_layout(_SET)
    got = (g[_F.ANGLE], g[_F.POSITION], g[_F.VELOCITY], g[_F.ANGULAR_VELOCITY], g.float_stride,
           s[_F.FORCE], s[_F.TORQUE], s.float_stride)
    want = ((K.POS_A, 1), (K.POS_X, 2), (K.POS_VX, 2), (K.POS_W, 1), K.POS_STRIDE,
            (K.DRIVE_FX, 2), (K.DRIVE_T, 1), K.DRIVE_STRIDE)
    if got != want:
        raise RuntimeError("unexpected pymunk.batch record layout; kbt.sim needs updating")


class Batch:
    """`world.batch` arenas simulated together; arena b runs simulation `runs[b]`."""

    def __init__(self, tree: Node, world: World, seed: int, runs: Sequence[int], record: bool = False):
        from . import _kernels as K
        from .vtree import VectorTree

        _check_layout()
        pymunk, pb, _, self._GET, self._SET = _pymunk()
        self._pb = pb
        self.tree, self.world, self.seed, self.runs = tree, world, seed, list(runs)
        self.record = record
        self.K = K
        w = world
        n, B = w.n_robots, len(self.runs)
        N = n * B
        self.n, self.N = n, N
        self.step_index = 0
        self.vt = VectorTree(tree, N)

        space = pymunk.Space()
        space.iterations = w.solver_iterations
        space.collision_slop = w.collision_slop
        self.space = space

        ist = np.zeros((K.NI, N), dtype=np.int64)  # one row per quantity: loops over robots stream
        fst = np.zeros((K.NF, N), dtype=np.float64)
        # Per run, standard normals for (step, robot, linear|angular), drawn in one call.
        noise = np.empty((B, w.n_steps, n, 2), dtype=np.float32)
        keys = np.empty(N, dtype=np.uint64)
        headings = np.empty(N)
        ts = w.tick_steps
        for b, run in enumerate(self.runs):
            rng = run_rng(seed, run)
            sl = slice(b * n, (b + 1) * n)
            headings[sl] = rng.uniform(-math.pi, math.pi, n)
            ist[K.I_PHASE, sl] = rng.integers(0, ts, n)
            fst[K.F_BIAS_V, sl] = rng.standard_normal(n) * w.linear_bias
            fst[K.F_BIAS_W, sl] = rng.standard_normal(n) * w.angular_bias
            keys[sl] = rng.integers(0, 2**64, dtype=np.uint64, endpoint=False)
            rng.standard_normal(out=noise[b], dtype=np.float32)
            fst[K.F_CX, sl] = b * (w.arena_width + ARENA_GAP)
            fst[K.F_ANGLE, sl] = headings[sl]
            fst[K.F_COS, sl] = np.cos(headings[sl])
            fst[K.F_SIN, sl] = np.sin(headings[sl])

        hw, hh = w.arena_width / 2, w.arena_height / 2
        start = self.start_positions(w)
        robot_f, wall_f = shape_frictions(w)
        for b in range(B):
            cx = b * (w.arena_width + ARENA_GAP)
            corners = [(cx - hw, -hh), (cx + hw, -hh), (cx + hw, hh), (cx - hw, hh)]
            for i in range(4):
                wall = pymunk.Segment(space.static_body, corners[i], corners[(i + 1) % 4], 0.0)
                wall.friction = wall_f
                space.add(wall)
        for r in range(N):
            body = pymunk.Body(1.0, robot_moment(w))
            x, y = start[r % n]
            body.position = (fst[K.F_CX, r] + x, y)
            body.angle = float(headings[r])
            disc = pymunk.Circle(body, w.robot_radius)
            disc.friction = robot_f
            space.add(body, disc)

        ist[K.I_HOPS_F, :] = w.hop_limit
        ist[K.I_HOPS_N, :] = w.hop_limit
        ist[K.I_SENSE_NEXT, :] = ist[K.I_PHASE, :]
        fst[K.F_DIST_F, :] = w.far_distance
        fst[K.F_DIST_N, :] = w.far_distance
        fst[K.F_AVG_F, :] = w.far_distance
        fst[K.F_AVG_N, :] = w.far_distance
        inbox = np.empty((N, K.B_HEARD + n), dtype=np.float64)
        for r in range(N):
            K.clear_inbox(inbox, r)
        # The median filter starts full of the start region.
        sense = np.empty((N, w.median_window), dtype=np.int8)
        for r in range(N):
            x, y = start[r % n]
            r2 = x * x + y * y
            sense[r, :] = K.NEST if r2 < w.nest_radius**2 else K.FOOD if r2 > w.food_radius**2 else K.GAP
        hist = np.zeros((N, 3, w.smoothing_window), dtype=np.float64)
        hist[:, 0:2, :] = w.far_distance

        P = kernel_params(w, record)
        P[K.P_N_KEYS] = self.vt.n_keys
        n_ticks = -(-w.n_steps // ts)
        self.rec_f = np.zeros((n_ticks if record else 0, N, 4), dtype=np.float64)
        self.rec_i = np.zeros((n_ticks if record else 0, N, 2), dtype=np.int8)
        self.rec_bb = np.zeros((n_ticks if record else 0, N, N_ENTRIES), dtype=np.float32)
        self.rec_draws = np.zeros((n_ticks if record else 0, N, self.vt.n_keys), dtype=np.float32)
        self.ist, self.fst, self.noise, self.keys = ist, fst, noise, keys
        self.sense, self.hist, self.inbox, self.P = sense, hist, inbox, P
        self.bb = np.zeros((N, N_ENTRIES), dtype=np.float32)
        self.draws = np.zeros((N, max(self.vt.n_keys, 1)), dtype=np.float32)
        self.counts = np.zeros((B, 2), dtype=np.int64)
        phase = ist[K.I_PHASE, :]
        self.groups = [np.flatnonzero(phase == p).astype(np.int64) for p in range(ts)]
        ms = w.message_steps
        self.senders = [np.flatnonzero(phase % ms == p).astype(np.int64) for p in range(ms)]
        self._gbuf = pb.Buffer()
        # pymunk lists the robots in insertion order, then the static body of the walls.
        n_records = self._read_poses().size // K.POS_STRIDE
        if n_records != N + 1:
            raise RuntimeError("pymunk.batch read an unexpected number of bodies")
        # The set writes every record, the static body's too: give it zeros.
        self.drive = np.zeros(n_records * K.DRIVE_STRIDE, dtype=np.float64)
        self._dbuf = pb.Buffer()
        self._dbuf.set_float_buf(self.drive)

    def _read_poses(self) -> np.ndarray:
        # (A buffer set with set_float_buf would save the frombuffer, but pymunk 7.4
        # overwrites its first element when reading into it.)
        self._gbuf.clear()
        self._pb.get_space_bodies(self.space, self._GET, self._gbuf)
        return np.frombuffer(self._gbuf.float_buf(), dtype=np.float64)

    @staticmethod
    def start_positions(w: World) -> list[tuple[float, float]]:
        """The start grid, centred on the nest, row by row."""
        return start_positions(w)

    def poses(self) -> np.ndarray:
        """(N, 3) [angle, x, y] of every robot now, x relative to its arena centre."""
        K = self.K
        rec = self._read_poses()[: self.N * K.POS_STRIDE].reshape(self.N, K.POS_STRIDE)
        return np.column_stack([rec[:, K.POS_A], rec[:, K.POS_X] - self.fst[K.F_CX], rec[:, K.POS_Y]])

    def advance(self, steps: int | None = None) -> None:
        """Simulate `steps` physics steps (default: to the end of the run)."""
        K, w = self.K, self.world
        end = w.n_steps if steps is None else min(w.n_steps, self.step_index + steps)
        space, gbuf, dbuf, vt = self.space, self._gbuf, self._dbuf, self.vt
        ist, fst, sense, hist, inbox = self.ist, self.fst, self.sense, self.hist, self.inbox
        bb, draws, keys, counts, P = self.bb, self.draws, self.keys, self.counts, self.P
        noise, drive, rec_f, rec_i = self.noise, self.drive, self.rec_f, self.rec_i
        groups, ts, dt = self.groups, len(self.groups), w.dt
        senders, ms = self.senders, len(self.senders)
        before, after = K.before_tick, K.after_tick
        get, set_ = self._pb.get_space_bodies, self._pb.set_space_bodies
        _GET, _SET = self._GET, self._SET
        # Every read refills the buffer's storage with the same number of records,
        # so it is never reallocated and one view of it serves every step (checked).
        pos = self._read_poses()
        for step in range(self.step_index, end):
            gbuf.clear()
            get(space, _GET, gbuf)
            if step % 128 == 0 and self._read_poses().ctypes.data != pos.ctypes.data:
                raise RuntimeError("pymunk.batch moved its buffer")
            group = groups[step % ts]
            before(step, group, pos, ist, fst, sense, hist, inbox, bb, draws, keys, counts, P)
            if self.record and group.size:
                t = ist[K.I_TICKS, group]
                self.rec_bb[t, group] = bb[group]
                self.rec_draws[t, group] = draws[group, : self.vt.n_keys]
            if group.size:
                vt.tick(bb, draws, group)
            after(step, group, senders[step % ms], pos, ist, fst, inbox, bb, keys, noise, drive, rec_f, rec_i, P)
            set_(space, _SET, dbuf)
            space.step(dt)
        self.step_index = end

    def results(self) -> list[RunResult]:
        k = resources(self.tree).k
        out = []
        for b, run in enumerate(self.runs):
            food, pickups = int(self.counts[b, 0]), int(self.counts[b, 1])
            traj = self.trajectory(b) if self.record else None
            out.append(RunResult(run, food, pickups, k * food / self.world.food_max, traj))
        return out

    def trajectory(self, b: int) -> Trajectory:
        sl = slice(b * self.n, (b + 1) * self.n)
        f, i = self.rec_f[:, sl], self.rec_i[:, sl]
        return Trajectory(f[..., 0].copy(), f[..., 1].copy(), f[..., 2].copy(), f[..., 3].copy(),
                          i[..., 0].copy(), i[..., 1].copy(), self.rec_bb[:, sl].copy(), self.rec_draws[:, sl].copy())


def kernel_params(w: World, record: bool = False) -> np.ndarray:
    """The world's constants as the kernels read them (kbt/sim/_kernels.py, P_*)."""
    from . import _kernels as K

    P = np.zeros(K.NP, dtype=np.float64)
    P[K.P_NEST2] = w.nest_radius**2
    P[K.P_FOOD2] = w.food_radius**2
    P[K.P_RANGE2] = w.message_range**2
    P[K.P_RECEPT] = w.reception_prob
    P[K.P_HOP_LIMIT] = w.hop_limit
    P[K.P_FAR] = w.far_distance
    P[K.P_MSG_STEPS] = w.message_steps
    P[K.P_SENSE_RATIO] = w.physics_rate / w.sensing_rate
    P[K.P_FWD] = w.forward_speed
    P[K.P_TURN] = w.turn_speed
    P[K.P_TURN_FWD] = w.turn_forward_speed
    P[K.P_OFFSET] = w.turn_centre_offset
    P[K.P_DAMP] = w.velocity_damping
    P[K.P_INERTIA] = robot_moment(w)
    P[K.P_SIG_V] = w.linear_noise
    P[K.P_SIG_W] = w.angular_noise
    P[K.P_N_LOCAL] = w.n_robots
    P[K.P_DT] = w.dt
    P[K.P_RECORD] = 1.0 if record else 0.0
    return P


