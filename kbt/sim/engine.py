"""Simulating the foraging world: the public API and the pymunk engine (the reference).

`simulate`/`evaluate` dispatch on `world.physics`: "kbt" runs each run alone
in kbt's C core (`kbt.sim.native`), "pymunk" runs batches as described
below.  Both draw every run's randomness from `run_rng(seed, i)` alike.

The pymunk engine: batches of arenas in one pymunk space.

A batch is `world.batch` arenas side by side in one pymunk space, each
running one simulation (a *run*) of the same tree.  Run i always simulates
in batch i // world.batch at slot i % world.batch, and a batch is always
simulated whole, so run i's result depends only on (tree, world, seed, i)
however runs are grouped into calls or spread over workers: arenas at
different coordinates round differently, and pymunk's contact order may
depend on its neighbours, so the layout is a fixed function of the run.

Per-run randomness comes from `np.random.SeedSequence([seed, i])`: the start
headings, control phases, motion biases and per-step motion noise are drawn
from it up front, plus a 64-bit key for the event draws (message receptions,
probm choices) that the kernels hash (kbt/sim/_kernels.py).

One physics step (10 Hz): read every body's pose and velocities
(pymunk.batch), sense and build the blackboards of the robots whose control
phase is now, tick the tree for them (kbt.sim.vtree), take their motors,
send messages, drive every body (a force and a torque that pull it toward
its motors' goal velocities, so that contacts still constrain it), step pymunk.

Robots are discs of unit mass with a disc's moment of inertia and friction,
as in the authors' Box2D simulator: contacts can push and turn them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from ..nodes import N_ENTRIES, Node
from ..resources import resources
from .world import World

ARENA_GAP = 1.0  # m of empty floor between neighbouring arenas in a batch


@dataclass(frozen=True)
class Trajectory:
    """One run's robots at each of their control steps (2 Hz), arrays of shape (ticks, robots).

    Robots tick at their own phases, so `time` differs between robots.  x, y
    are relative to the arena centre (the nest), heading the body's angle in
    radians (as the physics integrates it, not wrapped), motor the command the tree chose
    at that tick (0 off, 1 left, 2 right, 3 forward), carrying after the
    tick's food update.

    For replaying ticks through the interpreter (`kbt.interp`): `blackboard`,
    float32 (ticks, robots, 10), is the blackboard the robot's tree saw at the
    start of each of its ticks (entries 0..2 as the tree left them, 3..9 just
    sensed), and `draws`, float32 (ticks, robots, n_keys), the probm draws of
    that tick, column k for draw stream k (a probm's tag, else its pre-order
    ordinal: `kbt.encode.probm_offsets`); n_keys is 0 for a tree without
    probm.  Rows past a robot's last tick are zero.
    """

    time: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    motor: np.ndarray
    carrying: np.ndarray
    blackboard: np.ndarray | None = None
    draws: np.ndarray | None = None


@dataclass(frozen=True)
class RunResult:
    run: int
    food: int  # items delivered to the nest
    pickups: int  # times a robot picked up food
    fitness: float  # k * food / food_max
    trajectory: Trajectory | None = None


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


def run_rng(seed: int, run: int) -> np.random.Generator:
    """The generator of run `run` under `seed`: everything random in that run starts here."""
    return np.random.default_rng(np.random.SeedSequence([seed, run]))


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
        return [((c - (w.grid_cols - 1) / 2) * w.grid_spacing, (r - (w.grid_rows - 1) / 2) * w.grid_spacing)
                for r in range(w.grid_rows) for c in range(w.grid_cols)]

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


def start_positions(w: World) -> list[tuple[float, float]]:
    """The start grid, centred on the nest, row by row."""
    return Batch.start_positions(w)


def robot_moment(w: World) -> float:
    """A uniform disc's moment of inertia, m r^2 / 2, for unit mass (Box2D's for a circle)."""
    return 0.5 * w.robot_radius**2


def shape_frictions(w: World) -> tuple[float, float]:
    """(robot shape, wall shape) frictions giving the world's pair coefficients.

    pymunk takes the product of two shapes' frictions (Box2D, the square root
    of the product), so a robot shape gets sqrt(robot_friction), which makes
    robot-robot contacts robot_friction and robot-wall contacts robot shape x
    wall shape = wall_friction.  (The authors' values: 0.8 for robots, Box2D's
    default 0.2 for walls, mixing to sqrt(0.8 x 0.2) = 0.4.)
    """
    robot = math.sqrt(w.robot_friction)
    return robot, (w.wall_friction / robot if robot > 0 else 0.0)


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


def _check_runs(runs: Iterable[int], seed: int) -> list[int]:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UsageError(f"seed must be a non-negative integer, got {seed!r}")
    out = []
    for r in runs:
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise UsageError(f"run indices must be non-negative integers, got {r!r}")
        out.append(int(r))
    return out


def batch_runs(world: World, batch: int) -> range:
    """The runs that batch `batch` simulates."""
    return range(batch * world.batch, (batch + 1) * world.batch)


def batches_of(world: World, runs: Iterable[int]) -> list[int]:
    """The batches that hold `runs`, in order."""
    return sorted({r // world.batch for r in runs})


def run_batch(tree: Node, world: World, seed: int, batch: int, record: bool = False) -> list[RunResult]:
    """Simulate batch `batch` whole: the results of its `world.batch` runs."""
    sim = Batch(tree, world, int(seed), batch_runs(world, batch), record=record)
    sim.advance()
    return sim.results()


def units_of(world: World, runs: Iterable[int]) -> list[list[int]]:
    """The units of work that simulate `runs`, in order: each is simulated whole by `run_unit`.

    pymunk: a unit is a whole batch (`world.batch` arenas in one space), so
    runs outside `runs` may be simulated too; kbt's engine: one run each.
    """
    if world.physics == "pymunk":
        return [list(batch_runs(world, b)) for b in batches_of(world, runs)]
    return [[r] for r in dict.fromkeys(runs)]


def run_unit(tree: Node, world: World, seed: int, unit: Sequence[int], record: bool = False) -> list[RunResult]:
    """Simulate one unit of `units_of`: the results of its runs."""
    if world.physics == "pymunk":
        return run_batch(tree, world, seed, unit[0] // world.batch, record)
    from . import native

    return [native.run(tree, world, int(seed), r, record) for r in unit]


def iter_batches(tree: Node, world: World, seed: int, runs: Iterable[int], *,
                 record: bool = False) -> Iterator[list[RunResult]]:
    """Simulate the units holding `runs` (`units_of`), yielding each unit's results as it finishes."""
    for unit in units_of(world, _check_runs(runs, seed)):
        yield run_unit(tree, world, seed, unit, record)


def simulate(tree: Node, world: World = World(), seed: int = 0, runs: Sequence[int] | None = None, *,  # noqa: B008
             record: bool = False) -> list[RunResult]:
    """Simulate runs `runs` (default: range(world.runs)) of `tree`; results in the order of `runs`."""
    wanted = _check_runs(range(world.runs) if runs is None else runs, seed)
    done: dict[int, RunResult] = {}
    for results in iter_batches(tree, world, seed, wanted, record=record):
        done.update((res.run, res) for res in results)
    return [done[r] for r in wanted]


def evaluate(tree: Node, world: World, seed: int, runs: Sequence[int] | None = None) -> float:
    """The tree's fitness: mean over the runs (default: range(world.runs))."""
    results = simulate(tree, world, seed, runs)
    if not results:
        raise UsageError("evaluate needs at least one run")
    return float(np.mean([r.fitness for r in results]))
