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
import sys
from collections.abc import Iterable, Iterator, Sequence

from ..errors import UsageError
from ..fastclass import dataclass
from ..nodes import Node
from .world import World

TYPE_CHECKING = False  # (not typing's: importing typing is 4 ms of a plain `kbt sim`'s start-up)
if TYPE_CHECKING:
    import numpy as np

# The pymunk engine proper (Batch and its helpers) lives in kbt.sim._pymunk_engine, imported
# on first use so that kbt's own engine runs without numpy; its names stay reachable here.
_PYMUNK_NAMES = ("ARENA_GAP", "Batch", "kernel_params", "_pymunk", "_check_layout")


def __getattr__(name: str):
    if name in _PYMUNK_NAMES:
        from . import _pymunk_engine

        return getattr(_pymunk_engine, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    """What one run gave: food delivered, pickups, fitness, and (when recorded) its trajectory."""

    run: int
    food: int  # items delivered to the nest
    pickups: int  # times a robot picked up food
    fitness: float  # k * food / food_max
    trajectory: Trajectory | None = None


def run_rng(seed: int, run: int) -> np.random.Generator:
    """The generator of run `run` under `seed`: everything random in that run starts here."""
    import numpy as np

    return np.random.default_rng(np.random.SeedSequence([seed, run]))



def start_positions(w: World) -> list[tuple[float, float]]:
    """The start grid, centred on the nest, row by row."""
    return [((c - (w.grid_cols - 1) / 2) * w.grid_spacing, (r - (w.grid_rows - 1) / 2) * w.grid_spacing)
            for r in range(w.grid_rows) for c in range(w.grid_cols)]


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


def _is_integer(x) -> bool:
    # A Python int or a numpy integer (which exists only once numpy is imported), never a bool.
    if isinstance(x, bool):
        return False
    numpy = sys.modules.get("numpy")
    return isinstance(x, int) or (numpy is not None and isinstance(x, numpy.integer))


def _check_runs(runs: Iterable[int], seed: int) -> list[int]:
    if not _is_integer(seed) or seed < 0:
        raise UsageError(f"seed must be a non-negative integer, got {seed!r}")
    out = []
    for r in runs:
        if not _is_integer(r) or r < 0:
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
    from ._pymunk_engine import Batch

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


def simulate(tree: Node, world: World | None = None, seed: int = 0, runs: Sequence[int] | None = None, *,
             record: bool = False) -> list[RunResult]:
    """Simulate runs `runs` (default: range(world.runs)) of `tree` in `world` (default: the paper's,
    World()); results in the order of `runs`."""
    if world is None:  # (not a default World(): made at import, it cost every kbt start 0.3 ms)
        world = World()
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
    return mean([r.fitness for r in results])


def mean(values: Sequence[float]) -> float:
    """np.mean of a list of floats, bit for bit, without numpy: numpy's pairwise sum of the
    float64 values over their count (tests/test_crng.py holds it to np.mean)."""
    xs = [float(v) for v in values]
    if not xs:
        raise ValueError("mean of nothing")
    return _pairwise_sum(xs, 0, len(xs)) / len(xs)


def _pairwise_sum(xs: list[float], start: int, n: int) -> float:
    # numpy's pairwise summation: below 8 values a plain loop from 0.0; up to 128, eight
    # running sums combined as a tree, then the rest in order; beyond, halves at a multiple of 8.
    if n < 8:
        res = 0.0
        for i in range(start, start + n):
            res += xs[i]
        return res
    if n <= 128:
        r = xs[start:start + 8]
        i = 8
        while i < n - n % 8:
            for j in range(8):
                r[j] += xs[start + i + j]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for k in range(i, n):
            res += xs[start + k]
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(xs, start, n2) + _pairwise_sum(xs, start + n2, n - n2)
